"""The writer: what a design and machine set in a model (Edits, keyed as the design table keys them),
written into a spec; the weight-carrying rest lengths of equilibrium-mode springs; and the layouts
a design could not be written into faithfully, refused when the model loads."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from twin.core import names
from twin.core.design import Design
from twin.core.errors import InputError, ModelError
from twin.core.machine import Machine
from twin.model import control as control_mod
from twin.model import design_table
from twin.model import drive_loop
from twin.model import statics
from twin.model import variables as variables_mod
from twin.model.contract import Contract
from twin.model.design_table import Key
from twin.model.geometry import Geometry, quat_x, rot_x

INTEGRATORS = {name: getattr(mujoco.mjtIntegrator, f"mjINT_{name.upper()}") for name in names.INTEGRATORS}
REST_TOL = 1e-4  # an XML springlength this close to the drawn length means "no preload" (rounded text)


def integrator_name(value: int) -> str:
    for name, v in INTEGRATORS.items():
        if int(v) == int(value):
            return name
    return str(value)


@dataclasses.dataclass(frozen=True)
class Drawn:
    """What the writer lays every design out from: the model's contract and drawn geometry, and the
    values its XML gives that a design keeps or scales."""

    contract: Contract
    geometry: Geometry
    fixed_group_mass: float  # group bodies other than the tub and the unbalance (drum, motor, ...), kg
    base_masses: dict[str, float]  # every named body's mass in the spec
    damping_xml: dict[str, float]  # a controlled damper's off state: its own damping as drawn
    drive_gear: float
    drive_xml: tuple[bool, float, float]  # the spin actuator's forcelimited, forcerange as drawn
    loop: drive_loop.DrawnLoop  # the drive's speed loop as drawn (twin.model.drive_loop)


@dataclasses.dataclass
class Edits:
    """What a design and machine write into the model: each value by its design-table key
    (kind, name, attr), in the order written, with what set it (variables, machine values)."""

    writes: dict[Key, object] = dataclasses.field(default_factory=dict)
    sources: dict[Key, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    vectors: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # element: tub site -> anchor, world
    xml_drive: bool = False  # the drive as the XML draws it: the spec keeps its own
    integral: tuple[str, float] | None = None  # the PI drive's integral actuator: (the drum joint, its gear)

    def set(self, key: Key, x, *sources: str) -> None:
        self.writes[key] = x
        self.sources[key] = sources

    def of(self, kind: str, attr: str) -> dict[str, object]:
        """name -> value of every write of one kind and attribute."""
        return {n: x for (k, n, a), x in self.writes.items() if k == kind and a == attr}


def control_values(c: Contract, design: Design) -> dict[str, float]:
    """The law's parameters with a design: its control variables' values, the rest as the XML gives."""
    law = c.control
    values = law.values if law is not None else {}
    for v in c.variables:
        for t in v.targets:
            if t.kind == variables_mod.CONTROL:
                values[t.attr] = t.factor * design[v.name]
    return values


def edits(drawn: Drawn, design: Design, machine: Machine) -> Edits:
    """Every value the design and machine set (InputError for an impossible pair; the design is
    checked by the caller). Equilibrium-mode rest lengths under gravity come later (carry_weight)."""
    g, c = drawn.geometry, drawn.contract
    e = Edits()
    by_target = {(t.element, t.attr): v.name for v in c.variables for t in v.targets}
    e.set(("body", c.unbalance, "mass"), machine.unbalance_mass_kg, "machine.unbalance_mass_kg")
    e.set(("body", c.unbalance, "pos"), [machine.unbalance_radius_m * math.cos(machine.unbalance_angle_rad),
                                         machine.unbalance_offset_m,
                                         machine.unbalance_radius_m * math.sin(machine.unbalance_angle_rad)],
          "machine.unbalance_radius_m", "machine.unbalance_angle_rad", "machine.unbalance_offset_m")
    pairs, vectors = variables_mod.assignments(c.variables, design, g.vectors())
    tilt = None
    for t, x in pairs:
        if t.kind == "body":
            e.set(("body", t.element, "mass"), x, by_target[t.element, t.attr])
        elif t.kind == variables_mod.CONTROL:
            pass  # the law's numerics, below
        elif t.kind == "tilt":
            tilt = x
        else:
            e.set((t.kind, t.element, t.attr), x, by_target[t.element, t.attr])
    moved = {t.element for v in c.variables for t in v.targets if t.attr in variables_mod.ANCHORS}
    anchor_vars = tuple(dict.fromkeys(v.name for v in c.variables for t in v.targets
                                      if t.attr in variables_mod.ANCHORS or t.kind == "tilt"))
    tub_sites = g.tub_sites
    if tilt is not None:  # the tub turns about x through its centre; each anchor follows its attachment
        turn = rot_x(tilt - g.tilt)
        tub_sites = {k: g.tub_pos + turn @ (p - g.tub_pos) for k, p in g.tub_sites.items()}
        moved = {el.name for el in c.elements}
        q = np.empty(4)
        mujoco.mju_mulQuat(q, quat_x(tilt - g.tilt), g.tub_quat)
        e.set(("body", c.tub, "quat"), q / np.linalg.norm(q),
              *(v.name for v in c.variables if any(t.kind == "tilt" for t in v.targets)))
    placed = {}
    for el in c.elements:
        if el.name not in moved:
            continue
        anchor_world = tub_sites[el.name] + vectors[el.name]
        site = el.cabinet_site
        if site in placed and np.abs(placed[site][1] - anchor_world).max() > 1e-12:
            raise InputError(f"this design puts anchor site {site!r}, shared by {placed[site][0]} and "
                             f"{el.name}, in two places")
        placed[site] = (el.name, anchor_world)
        frame = g.anchors[site]
        e.set(("site", site, "spec_pos"), frame.spec_pos_for(anchor_world), *anchor_vars)
        e.set(("site", site, "pos"), frame.body_pos_for(anchor_world), *anchor_vars)
    e.vectors = vectors
    # The tub body takes whatever group mass the other group bodies leave.
    mass_vars = [v for v in c.variables for t in v.targets if t.kind == "body"]
    shifted = sum(e.writes["body", t.element, "mass"] - drawn.base_masses[t.element]
                  for v in c.variables for t in v.targets if t.kind == "body")
    others = drawn.fixed_group_mass + shifted + machine.unbalance_mass_kg
    tub_mass = machine.group_mass_kg - others
    if tub_mass <= 0:
        raise InputError(f"group_mass_kg {machine.group_mass_kg} kg is not more than the drum and unbalance "
                         f"masses it includes ({others:.4g} kg)")
    e.set(("body", c.tub, "mass"), tub_mass, "machine.group_mass_kg", "machine.unbalance_mass_kg",
          *(v.name for v in mass_vars))
    if c.cabinet_free:
        e.set(("body", c.cabinet, "mass"), machine.machine_mass_kg - machine.group_mass_kg,
              "machine.machine_mass_kg", "machine.group_mass_kg")
        for geom in c.feet + ((c.floor,) if c.floor else ()):
            e.set(("geom", geom, "friction"), machine.friction, "machine.friction")
    for el in c.elements:
        length = statics.length_of(vectors[el.name])
        if not length > 1e-9:
            raise InputError(f"element {el.name} has zero length in this design")
        if c.rest_length == "equilibrium":  # the drawn pose, preload added in compile() under gravity
            e.set(("tendon", el.name, "springlength"), length, *anchor_vars)
    spin = c.spin_actuator
    if machine.torque_limited:
        limit = machine.motor_torque_limit_Nm / abs(drawn.drive_gear)
        limited, lo, hi = drawn.drive_xml
        if limited and min(-lo, hi) > 0:  # the XML's range, asymmetric or not, scaled to the machine's limit
            scale = limit / min(-lo, hi)
            drive = (True, lo * scale if scale != 1 else lo, hi * scale if scale != 1 else hi)
        else:
            drive = (True, -limit, limit)
    else:  # the drive as the XML draws it
        drive = drawn.drive_xml
        e.xml_drive = True
    e.set(("actuator", spin, "forcelimited"), drive[0], "machine.motor_torque_limit_Nm")
    e.set(("actuator", spin, "forcerange"), drive[1:], "machine.motor_torque_limit_Nm")
    integral = integral_layout(drawn, machine)
    for key, (x, srcs) in drive_loop.writes(drawn.loop, spin, c.drum_joint, machine.speed_kp_Nms, machine.speed_ki_Nm,
                                            machine.motor_torque_limit_Nm, integral).items():
        e.set(key, x, *srcs)
    e.integral = (c.drum_joint, drawn.loop.gear) if integral else None
    numerics = {names.NUMERIC_MACHINE_MASS: ([machine.machine_mass_kg], ("machine.machine_mass_kg",)),
                names.NUMERIC_FRICTION: ([machine.friction], ("machine.friction",)),
                names.NUMERIC_DESIGN: (list(design.as_tuple()), c.variable_names)}
    law = c.control
    if law is not None:
        values = control_values(c, design)
        by_param = {t.attr: v.name for v in c.variables for t in v.targets if t.kind == variables_mod.CONTROL}
        numerics |= {control_mod.PREFIX + k: ([x], tuple(n for n in (by_param.get(k),) if n)) for k, x in values.items()}
        for d in law.dampers:
            c_low = e.writes.get(("tendon", d, "damping"), drawn.damping_xml[d])
            a = law.actuator(d)
            srcs = tuple(n for n in (by_param.get("c_high"), by_target.get((d, "damping"))) if n)
            e.set(("actuator", a, "gain"), -(values["c_high"] - c_low), *srcs)
            e.set(("actuator", a, "tau"), values["tau_s"], *(n for n in (by_param.get("tau_s"),) if n))
    for name, (value, srcs) in numerics.items():
        e.set(("numeric", name, "data"), value, *srcs)
    return e


def integral_layout(drawn: Drawn, machine: Machine) -> bool:
    """Whether a machine's model holds the PI drive's integral actuator: the XML draws it, or the
    machine's speed loop integrates (speed_ki_Nm > 0). Designs of one compiled base share this."""
    return drawn.loop.integral or machine.speed_integral


def write_spec(spec: mujoco.MjSpec, e: Edits) -> None:
    """The edits into a spec (the drive left as the XML draws it where the machine does not limit it;
    the PI drive's integral actuator added where the edits have one and the spec not)."""
    if e.integral is not None:
        drive_loop.add_integral(spec, *e.integral)
    for key, x in e.writes.items():
        if e.xml_drive and key[0] == "actuator" and key[2] in ("forcelimited", "forcerange"):
            continue
        design_table.write_spec(spec, key, x)


def write_options(spec: mujoco.MjSpec, gravity: np.ndarray, timestep_s: float | None, integrator: str | None) -> None:
    """A run's options into a spec (None: the model's own)."""
    spec.option.gravity = gravity
    if timestep_s is not None:
        spec.option.timestep = timestep_s
    if integrator is not None:
        if integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {integrator!r}; expected one of {', '.join(INTEGRATORS)}")
        spec.option.integrator = INTEGRATORS[integrator]


def group_ids(model: mujoco.MjModel, c: Contract) -> tuple[int, list[int], int, int]:
    """(tub, group bodies, unbalance, drum body) ids in a compiled model."""
    tub = model.body(c.tub).id
    group = [model.body(b).id for b in c.group_bodies]
    drum = int(model.jnt_bodyid[model.joint(c.drum_joint).id])
    return tub, group, model.body(c.unbalance).id, drum


def carry_weight(model: mujoco.MjModel, c: Contract, where: str, data: mujoco.MjData | None = None) -> None:
    """Shorten the springs so they hold the group's weight at the drawn pose (equilibrium mode)."""
    tub, group, ub, drum = group_ids(model, c)
    springs = [model.tendon(e.name).id for e in c.elements
               if model.tendon_stiffness[model.tendon(e.name).id] > 0]
    if not springs:
        raise ModelError(f"{where}: no spring to carry the group's weight")
    tensions = statics.weight_tensions(model, springs, statics.tub_dofs(model, tub), group, ub, drum,
                                       np.asarray(model.opt.gravity), data)
    for i, tension in zip(springs, tensions):
        length = float(model.tendon_lengthspring[i][1])
        k2, k3 = (float(x) for x in model.tendon_stiffnesspoly[i])
        rest = statics.rest_length(length, float(tension), float(model.tendon_stiffness[i]), k2, k3)
        if not rest > 0:
            raise InputError(f"spring {model.tendon(i).name} cannot carry the group's weight at this stiffness "
                             f"(its rest length would be {rest:.4g} m)")
        model.tendon_lengthspring[i] = [rest, rest]


# -- layouts a design cannot be written into faithfully (refused when the model loads) -------------------
def check_rest_lengths(plain: mujoco.MjSpec, c: Contract, g: Geometry, where: str) -> None:
    """In equilibrium mode twin sets the rest lengths: one written in the XML must mean the same
    (the drawn length, rounded), else it would be silently replaced. plain: the spec as written."""
    vectors = g.vectors()
    bad = []
    for e in c.elements:
        lo, hi = (float(x) for x in plain.tendon(e.name).springlength)
        drawn = statics.length_of(vectors[e.name])
        if lo >= 0 and (abs(lo - drawn) > REST_TOL * drawn or abs(hi - drawn) > REST_TOL * drawn):
            bad.append(f"{e.name} springlength {lo:g} (drawn length {drawn:.6g} m)")
    if bad:
        raise ModelError(f"{where}: twin:rest_length equilibrium sets the springs' rest lengths from the drawn "
                         f"pose, but the XML gives others: {'; '.join(bad)}; remove springlength, or declare "
                         "<text name=\"twin:rest_length\" data=\"xml\"/> to run the XML's preload")


def check_anchor_sharing(c: Contract, where: str) -> None:
    """An anchor site two elements share moves for both: a variable that moves it for only one of
    them cannot be written (it would move the other too)."""
    driven = {}
    for v in c.variables:
        for t in v.targets:
            if t.attr in variables_mod.ANCHORS:
                driven.setdefault(t.element, set()).add((v.name, t.attr, t.factor))
    by_site = {}
    for e in c.elements:
        by_site.setdefault(e.cabinet_site, []).append(e.name)
    bad = []
    for site, users in by_site.items():
        moves = [driven.get(u, set()) for u in users]
        if len(users) > 1 and any(moves) and any(m != moves[0] for m in moves):
            how = "; ".join(f"{u} by {', '.join(sorted(f'{n} ({a})' for n, a, _ in m)) or 'nothing'}"
                            for u, m in zip(users, moves))
            bad.append(f"anchor site {site!r} is shared by {', '.join(users)}, whose anchors are moved "
                       f"differently ({how})")
    if bad:
        raise ModelError(f"{where}: " + "; ".join(bad) + ": give each element its own anchor site, or "
                         "drive every element on the site with the same variables")


def check_dead_bands(spec: mujoco.MjSpec, c: Contract, where: str) -> None:
    """A springlength variable writes one rest length; a dead band (two lengths) would collapse."""
    bad = []
    for v in c.variables:
        for t in v.targets:
            if t.attr == "springlength":
                lo, hi = (float(x) for x in spec.tendon(t.element).springlength)
                if hi > lo >= 0:
                    bad.append(f"variable {v.name!r} sets {t.element}.springlength, whose XML springlength "
                               f"\"{lo:g} {hi:g}\" is a dead band; one value would collapse it to [{lo:g}, {lo:g}]")
    if bad:
        raise ModelError(f"{where}: " + "; ".join(bad) + ": drive a tendon with one springlength, or "
                         "leave the dead band out of the design")


# -- a batch of designs at once ------------------------------------------------------------------------------
def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, av, bw, bv = a[..., :1], a[..., 1:], b[..., :1], b[..., 1:]
    return np.concatenate([aw * bw - np.sum(av * bv, axis=-1, keepdims=True),
                           aw * bv + bw * av + np.cross(av, bv)], axis=-1)


def check_values(c: Contract, X: np.ndarray) -> None:
    """InputError naming the first design of a batch (X: designs x variables) with an unphysical
    value or law parameter, as TwinModel.check_design says it for one design."""
    for j, v in enumerate(c.variables):
        for t in v.targets:
            rule = variables_mod.ATTRIBUTES[t.attr][2]
            x = t.factor * X[:, j]
            bad = np.flatnonzero(x < 0 if rule == ">=0" else ~(x > 0) if rule == ">0" else np.zeros(len(x), bool))
            if bad.size:
                i = int(bad[0])
                raise InputError(f"design {v.name} = {X[i, j]:g} " + variables_mod.check_value(v, float(X[i, j])))
    if c.control is not None:
        values = control_arrays(c, X)
        for i in range(len(X)):  # the law's own rules, on the designs whose values differ from the XML's
            bad = control_mod.check_params(c.control.law, {k: float(x[i]) for k, x in values.items()})
            if bad:
                raise InputError(f"design {dict(zip(c.variable_names, X[i].tolist()))}: {bad[0]}")
            if not any(t.kind == variables_mod.CONTROL for v in c.variables for t in v.targets):
                break  # every design has the XML's law: checked once


def control_arrays(c: Contract, X: np.ndarray) -> dict[str, np.ndarray]:
    """The law's parameters of each design of a batch (control_values, designs x variables in)."""
    law = c.control
    values = {k: np.full(len(X), x) for k, x in (law.values if law is not None else {}).items()}
    for j, v in enumerate(c.variables):
        for t in v.targets:
            if t.kind == variables_mod.CONTROL:
                values[t.attr] = t.factor * X[:, j]
    return values


def edit_arrays(drawn: Drawn, X: np.ndarray, machine: dict[str, np.ndarray]) -> dict[Key, np.ndarray]:
    """edits() for a batch: X (n designs x the contract's variables) and each machine field as an (n,)
    array in; each design-table key's values out ((n,) or (n, k)), for every key edits() writes into
    the compiled model (not the spec-only site positions, nor the numerics, which MJWarp does not
    hold). Designs are checked as edits() checks them: InputError naming the first that fails."""
    g, c = drawn.geometry, drawn.contract
    n = len(X)
    check_values(c, X)
    out: dict[Key, np.ndarray] = {}
    ub_m, r, a = machine["unbalance_mass_kg"], machine["unbalance_radius_m"], machine["unbalance_angle_rad"]
    out["body", c.unbalance, "mass"] = ub_m
    out["body", c.unbalance, "pos"] = np.stack([r * np.cos(a), machine["unbalance_offset_m"], r * np.sin(a)], axis=1)
    vectors = {name: np.repeat(v[None], n, axis=0) for name, v in g.vectors().items()}
    tilt = None
    masses = {}
    for j, v in enumerate(c.variables):
        for t in v.targets:
            x = X[:, j] * t.factor
            if t.attr in variables_mod.ANCHORS:
                vectors[t.element][:, variables_mod.ANCHORS[t.attr]] = x
            elif t.kind == "body":
                masses[t.element] = x
                out["body", t.element, "mass"] = x
            elif t.kind == "tilt":
                tilt = x
            elif t.kind != variables_mod.CONTROL:
                out[t.kind, t.element, t.attr] = x
    moved = {t.element for v in c.variables for t in v.targets if t.attr in variables_mod.ANCHORS}
    tub_sites = {k: np.repeat(p[None], n, axis=0) for k, p in g.tub_sites.items()}
    if tilt is not None:
        turn = tilt - g.tilt
        cos, sin = np.cos(turn), np.sin(turn)
        for k, p in g.tub_sites.items():
            d = p - g.tub_pos
            tub_sites[k] = g.tub_pos + np.stack([np.full(n, d[0]), cos * d[1] - sin * d[2], sin * d[1] + cos * d[2]], axis=1)
        moved = {el.name for el in c.elements}
        q = _quat_mul(np.stack([np.cos(turn / 2), np.sin(turn / 2), np.zeros(n), np.zeros(n)], axis=1), g.tub_quat[None])
        out["body", c.tub, "quat"] = q / np.linalg.norm(q, axis=1, keepdims=True)
    placed: dict[str, tuple[str, np.ndarray]] = {}
    for el in c.elements:
        if el.name not in moved:
            continue
        world = tub_sites[el.name] + vectors[el.name]
        site = el.cabinet_site
        if site in placed:
            far = np.flatnonzero(np.abs(placed[site][1] - world).max(axis=1) > 1e-12)
            if far.size:
                raise InputError(f"this design puts anchor site {site!r}, shared by {placed[site][0]} and "
                                 f"{el.name}, in two places")
        placed[site] = (el.name, world)
        f = g.anchors[site]
        if f.frame_in_body is not None:
            pos, mat = f.frame_in_body
            out["site", site, "pos"] = pos + np.linalg.solve(f.spec_axes, (world - f.spec_origin).T).T @ mat.reshape(3, 3).T
        else:
            out["site", site, "pos"] = (world - f.body_origin) @ f.body_axes
    shifted = sum((masses[b] - drawn.base_masses[b] for b in masses), np.zeros(n))
    others = drawn.fixed_group_mass + shifted + ub_m
    tub_mass = machine["group_mass_kg"] - others
    bad = np.flatnonzero(~(tub_mass > 0))
    if bad.size:
        i = int(bad[0])
        raise InputError(f"group_mass_kg {machine['group_mass_kg'][i]} kg is not more than the drum and unbalance "
                         f"masses it includes ({others[i]:.4g} kg)")
    out["body", c.tub, "mass"] = tub_mass
    if c.cabinet_free:
        out["body", c.cabinet, "mass"] = machine["machine_mass_kg"] - machine["group_mass_kg"]
        for geom in c.feet + ((c.floor,) if c.floor else ()):
            out["geom", geom, "friction"] = machine["friction"]
    for el in c.elements:
        v = vectors[el.name]
        length = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] ** 2 + v[:, 2] * v[:, 2])
        if np.any(~(length > 1e-9)):
            raise InputError(f"element {el.name} has zero length in this design")
        if c.rest_length == "equilibrium":
            out["tendon", el.name, "springlength"] = length
    limit_Nm = machine["motor_torque_limit_Nm"]
    limited = np.isfinite(limit_Nm)
    xl, lo, hi = drawn.drive_xml
    limit = limit_Nm / abs(drawn.drive_gear)
    if xl and min(-lo, hi) > 0:
        scale = limit / min(-lo, hi)
        machine_range = np.stack([np.where(scale != 1, lo * scale, lo), np.where(scale != 1, hi * scale, hi)], axis=1)
    else:
        machine_range = np.stack([-limit, limit], axis=1)
    out["actuator", c.spin_actuator, "forcelimited"] = np.where(limited, True, xl)
    out["actuator", c.spin_actuator, "forcerange"] = np.where(limited[:, None], machine_range, np.array([lo, hi])[None])
    ki = machine["speed_ki_Nm"]
    integral = drawn.loop.integral or bool(np.any(ki > 0))
    for key, (x, _) in drive_loop.writes(drawn.loop, c.spin_actuator, c.drum_joint, machine["speed_kp_Nms"], ki,
                                         limit_Nm, integral).items():
        out[key] = np.broadcast_to(x, (n,) + np.shape(x)[1:]) if np.ndim(x) else np.full(n, x)
    law = c.control
    if law is not None:
        values = control_arrays(c, X)
        for d in law.dampers:
            c_low = out.get(("tendon", d, "damping"), np.full(n, drawn.damping_xml[d]))
            out["actuator", law.actuator(d), "gain"] = -(values["c_high"] - c_low)
            out["actuator", law.actuator(d), "tau"] = values["tau_s"]
    return out
