"""The MJCF model: load and check it by name, apply a design and machine, compile, export exactly."""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from twin.core import names

from twin.model import statics
from twin.model import variables as variables_mod
from twin.model.contract import Contract, add_sensors, resolve
from twin.core.design import PAPER_VARIABLES, Design
from twin.core.errors import InputError, ModelError
from twin.core.machine import Machine
from twin.core.units import GRAVITY  # the gravity a run switches on where the model's <option> has none

MODELS = ("washer2d", "washer3d", "washer2d_floor", "washer2d_sidemotor")
INTEGRATORS = {name: getattr(mujoco.mjtIntegrator, f"mjINT_{name.upper()}") for name in names.INTEGRATORS}
MASS_REL_TOL = 1e-9  # the compiled masses must be the requested ones to this (relative)
REST_TOL = 1e-4  # an XML springlength this close to the drawn length means "no preload" (rounded text)


def models_dir() -> Path:
    """The directory of shipped models (package data, so it works from any install)."""
    return Path(str(resources.files("twin") / "models"))


def default_model_path() -> Path:
    return models_dir() / "washer2d.xml"


def resolve_model_path(name_or_path: str | Path | None) -> Path:
    """A path to a model: a file path, or the name of a shipped model (e.g. 'washer2d')."""
    if name_or_path is None:
        return default_model_path()
    p = Path(name_or_path)
    if p.suffix != ".xml" and str(name_or_path) in MODELS:
        return models_dir() / f"{name_or_path}.xml"
    return p


def _one_line(msg) -> str:
    return " ".join(str(msg).split())


def _spec_from(xml: str, where: str) -> mujoco.MjSpec:
    try:
        return mujoco.MjSpec.from_string(xml)
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise ModelError(f"{where}: cannot parse MJCF: {_one_line(e)}") from None


def integrator_name(value: int) -> str:
    for name, v in INTEGRATORS.items():
        if int(v) == int(value):
            return name
    return str(value)


@dataclasses.dataclass(frozen=True)
class Geometry:
    """World positions at qpos0 that a design is laid out from."""

    tub_sites: dict[str, np.ndarray]
    cabinet_sites: dict[str, np.ndarray]
    cabinet_pos: np.ndarray
    cabinet_mat: np.ndarray

    def vectors(self) -> dict[str, np.ndarray]:
        """Each element's vector from its tub site to its cabinet anchor, as drawn."""
        return {e: self.cabinet_sites[e] - self.tub_sites[e] for e in self.tub_sites}


@dataclasses.dataclass(frozen=True)
class ModelOptions:
    """The model's own <option> values a run uses unless SimOptions overrides them."""

    timestep_s: float
    integrator: str
    gravity: tuple[float, float, float]

    @property
    def gravity_on(self) -> bool:
        return any(g != 0 for g in self.gravity)


@dataclasses.dataclass
class Edits:
    """What a design and machine write into the model, by element name (TwinModel.edits)."""

    tendons: dict[tuple[str, str], float] = dataclasses.field(default_factory=dict)  # (tendon, attr)
    joints: dict[tuple[str, str], float] = dataclasses.field(default_factory=dict)  # (joint, attr)
    body_mass: dict[str, float] = dataclasses.field(default_factory=dict)
    body_pos: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    site_pos: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    geom_friction: dict[str, float] = dataclasses.field(default_factory=dict)  # sliding friction
    numerics: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    drive: tuple[bool, float, float] = (False, 0.0, 0.0)  # the spin actuator's forcelimited, forcerange


def _geometry(model: mujoco.MjModel, c: Contract) -> Geometry:
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    cab = model.body(c.cabinet).id
    return Geometry(
        tub_sites={e.name: data.site(e.tub_site).xpos.copy() for e in c.elements},
        cabinet_sites={e.name: data.site(e.cabinet_site).xpos.copy() for e in c.elements},
        cabinet_pos=data.xpos[cab].copy(),
        cabinet_mat=data.xmat[cab].reshape(3, 3).copy(),
    )


def _numeric(spec: mujoco.MjSpec, name: str, default: float) -> float:
    n = spec.numeric(name)
    return float(n.data[0]) if n is not None and len(n.data) else default


class TwinModel:
    """A checked MJCF washer model. Holds its XML text (so it travels to workers as text)."""

    def __init__(self, xml: str, where: str = "<string>"):
        self.xml = xml
        self.where = where
        spec = _spec_from(xml, where)
        contract = resolve(spec, where)
        add_sensors(spec, contract)
        try:
            base = spec.compile()
        except Exception as e:
            raise ModelError(f"{where}: cannot compile MJCF: {_one_line(e)}") from None
        self.geometry = _geometry(base, contract)
        if contract.rest_length == "equilibrium":
            self._check_rest_lengths(contract)
        self.contract = self._settle_variables(spec, contract)
        c = self.contract
        tub, ub = base.body(c.tub).id, base.body(c.unbalance).id
        # Group bodies other than the tub and the unbalance (drum, motor, ...): their mass comes from
        # the XML (or a mass variable); the tub body takes what the machine's group mass leaves.
        self._fixed_group_mass = float(base.body_subtreemass[tub] - base.body_mass[tub] - base.body_mass[ub])
        self._base_masses = {b.name: float(spec.body(b.name).mass) for b in spec.bodies if b.name}
        self.machine = self._read_machine(spec, base)
        a = base.actuator(c.spin_actuator).id
        self._drive_gear = float(base.actuator_gear[a, 0])
        self._drive_xml = (bool(base.actuator_forcelimited[a]), *(float(v) for v in base.actuator_forcerange[a]))
        o = spec.option
        self.options = ModelOptions(float(o.timestep), integrator_name(o.integrator),
                                    tuple(float(g) for g in o.gravity))

    def __getstate__(self):
        """Pickled without the engine's compiled bases (twin.sim.engine keeps them here; they rebuild)."""
        state = dict(self.__dict__)
        state.pop("_engine_bases", None)
        return state

    def _check_rest_lengths(self, c: Contract) -> None:
        """In equilibrium mode twin sets the rest lengths: one written in the XML must mean the same
        (the drawn length, rounded), else it would be silently replaced."""
        plain = _spec_from(self.xml, self.where)
        vectors = self.geometry.vectors()
        bad = []
        for e in c.elements:
            lo, hi = (float(x) for x in plain.tendon(e.name).springlength)
            drawn = statics.length_of(vectors[e.name])
            if lo >= 0 and (abs(lo - drawn) > REST_TOL * drawn or abs(hi - drawn) > REST_TOL * drawn):
                bad.append(f"{e.name} springlength {lo:g} (drawn length {drawn:.6g} m)")
        if bad:
            raise ModelError(f"{self.where}: twin:rest_length equilibrium sets the springs' rest lengths from the drawn "
                             f"pose, but the XML gives others: {'; '.join(bad)}; remove springlength, or declare "
                             "<text name=\"twin:rest_length\" data=\"xml\"/> to run the XML's preload")

    # -- variables and the model's own design -------------------------------------------------------------
    def _settle_variables(self, spec: mujoco.MjSpec, c: Contract) -> Contract:
        """Read the model's own design; an implied paper variable the layout does not support is
        dropped with a note (a declared or listed one whose targets disagree is an error)."""
        vectors = self.geometry.vectors()
        exact = None
        declared = spec.numeric(names.NUMERIC_DESIGN)
        if declared is not None and len(declared.data) == len(c.variables):
            exact = dict(zip(c.variable_names, (float(x) for x in declared.data)))
        keep, notes, problems = [], list(c.notes), []
        for v in c.variables:
            _, bad = variables_mod.read_values(spec, (v,), vectors)
            if bad and v.optional:
                notes.append(f"{v.name} not implied: " + bad[0].split(": ", 1)[1])
            elif bad:
                problems += bad
            else:
                keep.append(v)
        if problems:
            raise ModelError(f"{self.where}: " + "; ".join(problems), problems)
        c = dataclasses.replace(c, variables=tuple(keep), notes=tuple(notes))
        self.design, _ = variables_mod.read_values(spec, c.variables, vectors, exact)
        for v in c.variables:
            bad = variables_mod.check_value(v, self.design[v.name])
            if bad:
                raise ModelError(f"{self.where}: variable {v.name!r} = {self.design[v.name]:g} in the XML {bad}")
        return c

    @property
    def name(self) -> str:
        return _spec_from(self.xml, self.where).modelname

    @property
    def variables(self) -> tuple[variables_mod.Variable, ...]:
        return self.contract.variables

    @property
    def variable_names(self) -> tuple[str, ...]:
        return self.contract.variable_names

    def spec(self) -> mujoco.MjSpec:
        """A fresh, independent MjSpec of the model as written, plus the sensors twin reads."""
        spec = _spec_from(self.xml, self.where)
        add_sensors(spec, self.contract)
        return spec

    def check_design(self, design: Design) -> Design:
        """The design if it gives exactly this model's variables with physical values, else InputError."""
        if not isinstance(design, Design):
            raise InputError(f"a design must be a twin.Design, got {type(design).__name__}")
        want = self.variable_names
        if design.names != want:
            missing = [n for n in want if n not in design.names]
            extra = [n for n in design.names if n not in want]
            detail = "; ".join(([f"missing {', '.join(missing)}"] if missing else [])
                               + ([f"unknown {', '.join(extra)}"] if extra else [])) or "in another order"
            raise InputError(f"the design's variables ({', '.join(design.names) or 'none'}) are not this model's "
                             f"({', '.join(want) or 'none'}): {detail}")
        for v in self.variables:
            bad = variables_mod.check_value(v, design[v.name])
            if bad:
                raise InputError(f"design {v.name} = {design[v.name]:g} {bad}")
        return design

    def space(self):
        """The design space the model declares: each variable's levels or bounds (the paper's 8
        levels for k c xs zs xd zd that declare neither). InputError if a variable has no range."""
        from twin.core.space import PAPER_LEVELS, DesignSpace, Gene

        genes, loose = [], []
        for v in self.variables:
            if v.levels is not None:
                genes.append(Gene(v.name, v.levels[0], v.levels[-1], v.levels))
            elif v.bounds is not None:
                genes.append(Gene(v.name, *v.bounds))
            elif v.name in PAPER_VARIABLES:
                lv = PAPER_LEVELS[v.name]
                genes.append(Gene(v.name, lv[0], lv[-1], lv))
            else:
                loose.append(v.name)
        if loose:
            raise InputError(f"variable(s) {', '.join(loose)} of {self.where} have no range: declare "
                             f"<numeric name=\"twin:levels:{loose[0]}\" .../> or twin:bounds:{loose[0]}, or give "
                             "`space='FILE.toml'`")
        return DesignSpace(tuple(genes), self.design, f"model:{self.name}")

    def _read_machine(self, spec: mujoco.MjSpec, model: mujoco.MjModel) -> Machine:
        c = self.contract
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        x, y, z = self._unbalance_in_drum(model, data)
        return Machine(
            group_mass_kg=float(model.body_subtreemass[model.body(c.tub).id]),
            unbalance_mass_kg=float(model.body_mass[model.body(c.unbalance).id]),
            unbalance_radius_m=math.hypot(x, z),
            unbalance_angle_rad=math.atan2(z, x),
            machine_mass_kg=_numeric(spec, names.NUMERIC_MACHINE_MASS, Machine.machine_mass_kg),
            friction=_numeric(spec, names.NUMERIC_FRICTION, Machine.friction),
            unbalance_offset_m=y,
            motor_torque_limit_Nm=_torque_limit(model, c.spin_actuator),
        )

    def _unbalance_in_drum(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """The unbalance's centre of mass in the drum body's frame (its hinge runs along y), from the
        body tree's local poses (exact for an unbalance body placed directly on the drum)."""
        drum = model.jnt_bodyid[model.joint(self.contract.drum_joint).id]
        b = model.body(self.contract.unbalance).id
        point = model.body_ipos[b].copy()
        if np.any(point):
            point = _rotate(model.body_quat[b], point)
        point = model.body_pos[b] + point
        while model.body_parentid[b] != drum:
            b = int(model.body_parentid[b])
            if b == 0:  # not below the drum (the contract checks it turns with it): world frame
                return data.xmat[drum].reshape(3, 3).T @ (data.xipos[model.body(self.contract.unbalance).id]
                                                          - data.xpos[drum])
            point = model.body_pos[b] + _rotate(model.body_quat[b], point)
        return point

    # -- writing a design and machine into a spec ---------------------------------------------------------
    def gravity_vector(self, gravity: bool | None = None) -> np.ndarray:
        """The gravity a run uses: the model's own (None), or on (the model's vector, else -9.81 z) / off."""
        own = np.array(self.options.gravity, float)
        if gravity is None:
            g = own
        elif gravity:
            g = own if self.options.gravity_on else np.array([0.0, 0.0, -GRAVITY])
        else:
            g = np.zeros(3)
        if self.contract.needs_gravity and not np.any(g):
            why = "its cabinet stands on feet" if self.contract.cabinet_free else "it declares twin:gravity"
            raise InputError(f"{self.where} cannot run without gravity ({why})")
        return g

    def edits(self, design: Design, machine: Machine) -> Edits:
        """Every value the design and machine set, checked (InputError for an impossible pair).

        The one source of what a design changes: build_spec writes these into a spec, twin.sim.engine
        into a compiled model. Equilibrium-mode rest lengths under gravity come later (_carry_weight).
        """
        self.check_design(design)
        g, c = self.geometry, self.contract
        e = Edits()
        e.body_mass[c.unbalance] = machine.unbalance_mass_kg
        e.body_pos[c.unbalance] = [machine.unbalance_radius_m * math.cos(machine.unbalance_angle_rad),
                                   machine.unbalance_offset_m,
                                   machine.unbalance_radius_m * math.sin(machine.unbalance_angle_rad)]
        pairs, vectors = variables_mod.assignments(c.variables, design, g.vectors())
        for t, x in pairs:
            if t.kind == "body":
                e.body_mass[t.element] = x
            else:
                (e.tendons if t.kind == "tendon" else e.joints)[t.element, t.attr] = x
        moved = {t.element for v in c.variables for t in v.targets if t.attr in variables_mod.ANCHORS}
        for el in c.elements:
            if el.name in moved:
                anchor_world = g.tub_sites[el.name] + vectors[el.name]
                e.site_pos[el.cabinet_site] = g.cabinet_mat.T @ (anchor_world - g.cabinet_pos)
        # The tub body takes whatever group mass the other group bodies leave.
        shifted = sum(e.body_mass[t.element] - self._base_masses[t.element]
                      for v in c.variables for t in v.targets if t.kind == "body")
        others = self._fixed_group_mass + shifted + machine.unbalance_mass_kg
        tub_mass = machine.group_mass_kg - others
        if tub_mass <= 0:
            raise InputError(f"group_mass_kg {machine.group_mass_kg} kg is not more than the drum and unbalance "
                             f"masses it includes ({others:.4g} kg)")
        e.body_mass[c.tub] = tub_mass
        if c.cabinet_free:
            e.body_mass[c.cabinet] = machine.machine_mass_kg - machine.group_mass_kg
            for geom in c.feet + ((c.floor,) if c.floor else ()):
                e.geom_friction[geom] = machine.friction
        for el in c.elements:
            length = statics.length_of(vectors[el.name])
            if not length > 1e-9:
                raise InputError(f"element {el.name} has zero length in this design")
            if c.rest_length == "equilibrium":  # the drawn pose, preload added in compile() under gravity
                e.tendons[el.name, "springlength"] = length
        if machine.torque_limited:
            limit = machine.motor_torque_limit_Nm / abs(self._drive_gear)
            e.drive = (True, -limit, limit)
        else:  # the drive as the XML draws it
            e.drive = self._drive_xml
        e.numerics = {names.NUMERIC_MACHINE_MASS: [machine.machine_mass_kg], names.NUMERIC_FRICTION: [machine.friction],
                      names.NUMERIC_DESIGN: list(design.as_tuple())}
        return e

    def build_spec(self, design: Design, machine: Machine, gravity: bool | None = None,
                   timestep_s: float | None = None, integrator: str | None = None) -> mujoco.MjSpec:
        """The model's spec with the design, machine and run options written in (the single editing path).

        Rest lengths of equilibrium-mode springs under gravity need the compiled model; use
        compile() / export_xml(), which finish them.
        """
        e = self.edits(design, machine)
        spec = self.spec()
        for (name, attr), x in e.tendons.items():
            variables_mod.set_attribute(spec, "tendon", name, attr, x)
        for (name, attr), x in e.joints.items():
            variables_mod.set_attribute(spec, "joint", name, attr, x)
        for name, mass in e.body_mass.items():
            spec.body(name).mass = mass
        for name, pos in e.body_pos.items():
            spec.body(name).pos = pos
        for name, pos in e.site_pos.items():
            spec.site(name).pos = pos
        for name, friction in e.geom_friction.items():
            spec.geom(name).friction[0] = friction
        if machine.torque_limited:  # MuJoCo clips the drive's force: a profile it cannot follow is reported
            a = spec.actuator(self.contract.spin_actuator)
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.forcerange = list(e.drive[1:])
        spec.option.gravity = self.gravity_vector(gravity)
        if timestep_s is not None:
            spec.option.timestep = timestep_s
        if integrator is not None:
            if integrator not in INTEGRATORS:
                raise InputError(f"unknown integrator {integrator!r}; expected one of {', '.join(INTEGRATORS)}")
            spec.option.integrator = INTEGRATORS[integrator]
        for name, value in e.numerics.items():
            n = spec.numeric(name)
            if n is None:
                n = spec.add_numeric(name=name, size=len(value))
            n.size = len(value)
            n.data = value
        return spec

    def _built(self, design: Design | None, machine: Machine | None, gravity: bool | None,
               timestep_s: float | None = None, integrator: str | None = None, trim=None):
        """(spec, model) of a design and machine, checked; trim(spec), if given, edits the spec before it
        compiles (twin.sim.engine leaves out parts its runs do not need). The spec keeps the drawn lengths of
        equilibrium-mode springs (export_xml notes the rest lengths that ran)."""
        design = self.design if design is None else design
        machine = machine or self.machine
        spec = self.build_spec(design, machine, gravity, timestep_s, integrator)
        if trim is not None:
            trim(spec)
        try:
            model = spec.compile()
        except Exception as e:
            raise ModelError(f"{self.where}: cannot compile MJCF with this design: {_one_line(e)}") from None
        if self.contract.rest_length == "equilibrium" and np.any(model.opt.gravity):
            self._carry_weight(model)
        self._check_compiled(spec, model, machine)
        return spec, model

    def _ids(self, model: mujoco.MjModel):
        c = self.contract
        tub = model.body(c.tub).id
        group = [model.body(b).id for b in c.group_bodies]
        drum = int(model.jnt_bodyid[model.joint(c.drum_joint).id])
        return tub, group, model.body(c.unbalance).id, drum

    def _carry_weight(self, model: mujoco.MjModel, data: mujoco.MjData | None = None) -> None:
        """Shorten the springs so they hold the group's weight at the drawn pose (equilibrium mode)."""
        tub, group, ub, drum = self._ids(model)
        springs = [model.tendon(e.name).id for e in self.contract.elements
                   if model.tendon_stiffness[model.tendon(e.name).id] > 0]
        if not springs:
            raise ModelError(f"{self.where}: no spring to carry the group's weight")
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

    def _check_compiled(self, spec: mujoco.MjSpec, model: mujoco.MjModel, machine: Machine,
                        data: mujoco.MjData | None = None) -> None:
        """The masses and unbalance that run must be the machine's, or a ModelError that says why not.

        data: a scratch MjData of the model's sizes to use (reset here), else a new one.
        """
        c = self.contract
        tub, _, ub, _ = self._ids(model)
        data = statics.scratch(model, data)
        mujoco.mj_kinematics(model, data)
        x, y, z = self._unbalance_in_drum(model, data)
        got = {"group_mass_kg": float(model.body_subtreemass[tub]), "unbalance_mass_kg": float(model.body_mass[ub]),
               "unbalance_radius_m": math.hypot(x, z), "unbalance_offset_m": float(y)}
        want = {k: getattr(machine, k) for k in got}
        if c.cabinet_free:
            cab = model.body(c.cabinet).id
            got["machine_mass_kg"] = float(model.body_subtreemass[cab])
            want["machine_mass_kg"] = machine.machine_mass_kg
        bad = [k for k in got if not math.isclose(got[k], want[k], rel_tol=MASS_REL_TOL, abs_tol=1e-12)]
        if got["unbalance_radius_m"] > 0 and not bad:
            err = math.remainder(math.atan2(z, x) - machine.unbalance_angle_rad, 2 * math.pi)
            if abs(err) > 1e-9:
                bad.append("unbalance_angle_rad")
                got["unbalance_angle_rad"], want["unbalance_angle_rad"] = math.atan2(z, x), machine.unbalance_angle_rad
        if bad:
            listing = ", ".join(f"{k} {got[k]:.6g} instead of {want[k]:.6g}" for k in bad)
            why = ("<compiler inertiafromgeom=\"true\"> makes MuJoCo compute every mass from the geoms; use "
                   "inertiafromgeom=\"auto\" or \"false\" with <inertial> elements"
                   if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
                   else "check the unbalance body's <inertial pos> and the compiler's mass settings")
            raise ModelError(f"{self.where}: the compiled model does not run the requested machine ({listing}): {why}")

    def compile(self, design: Design | None = None, machine: Machine | None = None,
                gravity: bool | None = None, timestep_s: float | None = None,
                integrator: str | None = None) -> mujoco.MjModel:
        """The MjModel of a design and machine (None: the model's own), checked after compiling."""
        return self._built(design, machine, gravity, timestep_s, integrator)[1]

    def rest_pose(self, model: mujoco.MjModel, data: mujoco.MjData | None = None) -> np.ndarray | None:
        """qpos where the group rests in a compiled model, or None when the drawn pose already does
        (always in equilibrium mode). twin.model.statics explains how it is found; data: a scratch MjData."""
        if self.contract.rest_length == "equilibrium":
            return None
        tub, group, ub, drum = self._ids(model)
        return statics.rest_pose(model, tub, group, ub, drum, np.asarray(model.opt.gravity), data)

    def export_xml(self, design: Design | None = None, machine: Machine | None = None,
                   gravity: bool | None = None, timestep_s: float | None = None,
                   integrator: str | None = None) -> str:
        """MJCF text of the model as it runs with the design, machine and options; reloading it
        reproduces them exactly."""
        spec, model = self._built(design, machine, gravity, timestep_s, integrator)
        note = None
        if self.contract.rest_length == "equilibrium" and np.any(model.opt.gravity):
            ran = ", ".join(f"{e.name} {float(model.tendon_lengthspring[model.tendon(e.name).id][0])!r} m"
                            for e in self.contract.elements if model.tendon_stiffness[model.tendon(e.name).id] > 0)
            note = (f" exported by twin. twin:rest_length equilibrium: springlength holds the drawn lengths, and the "
                    f"springs carry the group's weight with the rest lengths twin derives from them; as run: {ran} ")
        return exact_xml(spec, note)


def _torque_limit(model: mujoco.MjModel, actuator: str) -> float:
    """The drive's torque limit on the drum (N m): the spin actuator's forcerange times its gear
    (the smaller side of an asymmetric range); inf where the force is not limited."""
    a = model.actuator(actuator)
    if not model.actuator_forcelimited[a.id]:
        return math.inf
    lo, hi = (float(v) for v in model.actuator_forcerange[a.id])
    limit = min(-lo, hi) * abs(float(a.gear[0]))
    if not limit > 0:
        raise ModelError(f"actuator {actuator!r}: forcerange {lo:g} {hi:g} leaves the drive no torque to turn the drum")
    return limit


def _rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, float), np.asarray(quat, float))
    return out


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(values))


def exact_xml(spec: mujoco.MjSpec, note: str | None = None) -> str:
    """spec.to_xml() with every value twin writes restored to full double precision.

    MuJoCo's writer keeps 6 significant digits; a design must survive the round trip bit for bit.
    note: a comment put first in the model.
    """
    spec.compile()  # to_xml wants a compiled spec
    root = ET.fromstring(spec.to_xml())
    if note:
        root.insert(0, ET.Comment(note))
    for el in root.iter("site"):
        s = spec.site(el.get("name", ""))
        if s is not None:
            el.set("pos", _fmt(s.pos))
    for el in root.iter("body"):
        b = spec.body(el.get("name", ""))
        if b is None:
            continue
        el.set("pos", _fmt(b.pos))
        inertial = el.find("inertial")
        if inertial is not None:
            inertial.set("mass", _fmt(b.mass))
    for el in root.iter("spatial"):
        t = spec.tendon(el.get("name", ""))
        if t is None:
            continue
        for attr in ("stiffness", "damping"):
            v = np.asarray(getattr(t, attr))
            el.set(attr, _fmt(v[:1] if not v[1:].any() else v))
        el.set("springlength", _fmt(t.springlength))
        el.set("frictionloss", _fmt(t.frictionloss))
    for el in root.iter("joint"):
        j = spec.joint(el.get("name", ""))
        if j is None:
            continue
        for attr in ("stiffness", "damping"):
            v = np.asarray(getattr(j, attr))
            if v.any():
                el.set(attr, _fmt(v[:1] if not v[1:].any() else v))
        if j.frictionloss:
            el.set("frictionloss", _fmt(j.frictionloss))
    for el in root.iter("numeric"):
        n = spec.numeric(el.get("name", ""))
        if n is not None:
            el.set("data", _fmt(n.data))
    for group in root.iter("actuator"):
        for el in group:
            a = spec.actuator(el.get("name", ""))
            if a is not None and a.forcelimited == mujoco.mjtLimited.mjLIMITED_TRUE:
                el.set("forcelimited", "true")
                el.set("forcerange", _fmt(a.forcerange))
    opt = root.find("option")
    if opt is None:
        opt = ET.Element("option")
        root.insert(1, opt)
    opt.set("gravity", _fmt(spec.option.gravity))
    opt.set("timestep", _fmt(spec.option.timestep))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def load_model(path: str | Path | None = None) -> TwinModel:
    """Load and check a model file (default: the shipped washer2d.xml, or a shipped model's name)."""
    p = resolve_model_path(path)
    if p.is_dir():
        raise ModelError(f"model path {str(p)!r} is a directory, not an MJCF file")
    try:
        xml = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ModelError(f"model file {str(p)!r} not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(f"cannot read model file {str(p)!r}: {_one_line(e)}") from None
    return TwinModel(xml, where=str(p))
