"""The local engine behind simulate and evaluate: designs written into compiled models, many washers
in one MjModel, and each chunk's rollout running while the chunk before it is post-processed.

Why: one mj_step of a 3-DOF washer is mostly fixed cost, and compiling an MJCF per design takes
about 2 ms. Per model and run options a base is compiled once through the spec path
(TwinModel._built: the same checks and refusals), then each design's values (TwinModel.edits) are
written into a copy of it (mj_setConst after), and copied from there into one world's slots of a
model holding several washers (attached under name prefixes; they share nothing). The results are
those of one compiled model per design (SimOptions(engine="models")): bit for bit where no constraint
solver runs, and within solver precision (~1e-14) where one does (tests/test_engine.py).

A model of many worlds runs with MuJoCo's auto-reset off: when one world blows up the model stops
(its time stalls) instead of resetting every world. Its culprit (the DOF MuJoCo names, or the
world that left its bounds) is run alone on the one-model-per-design path, for the old status and
message, and the other designs of that model run again without it, so one bad design never spoils
a batch.

Fallbacks (plan() names them): contact models run one world per model, measured fastest
(WORLDS; SimOptions(worlds=N) still batches them, each world's contacts on a bit of its own); a
model whose contacts use more than one contype/conaffinity mask, or whose state holds more than
time, qpos, qvel and act, runs one world per model; a model the compiled-model writer cannot
reproduce (checked against the spec path once per base) compiles every design from its spec.
"""

from __future__ import annotations

import collections
import concurrent.futures
import copy
import dataclasses
import functools
import itertools
import re
import threading
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator, Sequence

import mujoco
import numpy as np

from twin import names
from twin import simulation as sim
from twin.contract import com_sensor
from twin.design import Design
from twin.errors import TwinError
from twin.machine import Machine
from twin.model import Edits, TwinModel
from twin.profiles import SpinProfile

# Washers per MjModel by what a step involves, from scripts/bench.py --worlds (designs/s per thread,
# 12 s RK4 runs, 2 cores): plain (washer2d, washer3d) gains ~2x by 16-32 worlds and little beyond;
# a friction solver (washer2d_sidemotor) ~1.5x by 4-8; contacts (washer2d_floor) none: all worlds
# share one collision broadphase that grows with their square, so contact models run one per model.
WORLDS = {"plain": 32, "constraints": 8, "contacts": 1}
MAX_CONTACT_WORLDS = 31  # each world's colliding geoms get a contype/conaffinity bit of their own
HUGE_STATE = 1e8  # a world with |qpos| or |qvel| beyond this has blown up, whatever else it shows
FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
IN_FLIGHT = 2  # chunks prepared or rolling out while one is post-processed
_ROLLOUTS = threading.Lock()  # one rollout at a time: MuJoCo's warning handler is process-wide
_AT_DOF = re.compile(r"at DOF (\d+)")


@dataclasses.dataclass(frozen=True)
class Plan:
    """How the engine runs a model: washers per MjModel, how designs get into models, and why not more."""

    worlds: int
    writer: str  # "compiled": written into a compiled base; "spec": compiled from the MJCF per design
    kind: str  # plain | constraints | contacts
    notes: tuple[str, ...] = ()


def plan(twin: TwinModel, options: sim.SimOptions | None = None, detail: str = "metrics") -> Plan:
    """What the engine does with this model and these options (it builds the base to find out)."""
    options = options or sim.SimOptions()
    base = _base(twin, options, detail, twin.design, twin.machine)
    return Plan(base.worlds_max(options), "compiled" if base.fast else "spec", base.kind,
                tuple(base.notes + base.why_one(options)))


def metric_sensors(twin: TwinModel) -> set[str]:
    """The sensors some metric reads: tub position, drum speed and angle, the group's centre-of-mass
    accelerations (the cabinet force), and the 3D and floor series (simulation._extra_series)."""
    keep = {names.SENSOR_TUB_POS, names.SENSOR_DRUM_SPEED, names.SENSOR_DRUM_ANGLE, names.SENSOR_TUB_QUAT,
            names.SENSOR_CABINET_POS, "tub_front_pos", "tub_rear_pos"}
    keep |= {com_sensor(b) for b in twin.contract.group_bodies}
    keep |= {s.name for s in twin.spec().sensors if s.name.startswith("foot_")}
    return keep


def trim(spec: mujoco.MjSpec, sensors: set[str] | None = None, geoms: bool = False) -> None:
    """Leave out of an engine model what its runs never read: the sensors not in `sensors` (None:
    keep all), the lights, and with geoms=True every geom (base_trim decides when that is safe)."""
    if sensors is not None:
        for s in [s for s in spec.sensors if s.name not in sensors]:
            spec.delete(s)
    for item in list(spec.lights) + (list(spec.geoms) if geoms else []):
        spec.delete(item)


# Sensors that read geoms (directly, or rays and contacts against them): a model with one keeps its geoms.
_GEOM_SENSORS = {int(getattr(mujoco.mjtSensor, f"mjSENS_{n}")) for n in
                 ("RANGEFINDER", "TOUCH", "CONTACT", "GEOMDIST", "GEOMNORMAL", "GEOMFROMTO")
                 if hasattr(mujoco.mjtSensor, f"mjSENS_{n}")}


def _geoms_idle(model: mujoco.MjModel) -> bool:
    """Whether the geoms take no part in a run: nothing can touch, no fluid, no sensor or tendon
    reads them (their masses were folded into the bodies' when it compiled; base_trim checks that)."""
    geom = int(mujoco.mjtObj.mjOBJ_GEOM)
    wraps = {int(mujoco.mjtWrap.mjWRAP_SPHERE), int(mujoco.mjtWrap.mjWRAP_CYLINDER)}
    return not (_can_touch(model) or model.opt.density or model.opt.viscosity or np.any(model.opt.wind)
                or np.any(model.sensor_objtype == geom) or np.any(model.sensor_reftype == geom)
                or any(int(t) in _GEOM_SENSORS for t in model.sensor_type)
                or any(int(w) in wraps for w in model.wrap_type) or model.nflex)


_INERTIAL = ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_subtreemass", "dof_M0",
             "body_invweight0", "dof_invweight0", "tendon_invweight0", "actuator_acc0", "tendon_length0")


def _model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {f: getattr(model, f) for f in dir(model)
            if not f.startswith("_") and isinstance(getattr(model, f, None), np.ndarray)}


def differences(a: mujoco.MjModel, b: mujoco.MjModel) -> list[str]:
    """The MjModel arrays and options in which two models differ (bit for bit, NaN equal to NaN)."""
    out = []
    x, y = _model_arrays(a), _model_arrays(b)
    for f in sorted(set(x) | set(y)):
        if f not in x or f not in y or x[f].shape != y[f].shape or not np.array_equal(
                x[f], y[f], equal_nan=x[f].dtype.kind == "f"):
            out.append(f)
    for f in ("timestep", "integrator", "disableflags", "enableflags", "gravity", "cone", "solver",
              "iterations", "tolerance", "impratio", "jacobian"):
        if not np.array_equal(np.asarray(getattr(a.opt, f)), np.asarray(getattr(b.opt, f))):
            out.append(f"opt.{f}")
    return out


def _perturbed(design: Design, machine: Machine) -> tuple[Design, Machine]:
    """A design and machine near the given ones with every value changed (the writer's self-check)."""
    n = max(1, len(design.names))
    d = Design.of(design.names, [v * (1 + 1e-3 * (k + 1) / n) for k, v in enumerate(design.as_tuple())])
    m = machine.replace(group_mass_kg=machine.group_mass_kg * 1.001,
                        unbalance_mass_kg=machine.unbalance_mass_kg * 1.002,
                        unbalance_radius_m=machine.unbalance_radius_m * 1.003,
                        unbalance_angle_rad=machine.unbalance_angle_rad + 0.01,
                        unbalance_offset_m=machine.unbalance_offset_m + 1e-3,
                        machine_mass_kg=machine.machine_mass_kg * 1.001, friction=machine.friction * 1.01,
                        motor_torque_limit_Nm=machine.motor_torque_limit_Nm * 1.01)  # inf stays inf
    return d, m


class Base:
    """One model under one set of run options: compiled through the spec path once, then written into."""

    def __init__(self, twin: TwinModel, options: sim.SimOptions, detail: str, design: Design, machine: Machine):
        self.twin, self.detail = twin, detail
        self.run = dict(gravity=options.gravity, timestep_s=options.timestep_s, integrator=options.integrator)
        self.lock = threading.Lock()  # the scratch data serves one design at a time
        sensors = metric_sensors(twin) if detail == "metrics" else None
        self.trim = functools.partial(trim, sensors=sensors)
        self.spec, self.model = twin._built(design, machine, trim=self.trim, **self.run)
        if _geoms_idle(self.model):  # geoms cost kinematics every step: leave them out, masses unchanged
            bare = functools.partial(trim, sensors=sensors, geoms=True)
            spec, model = twin._built(design, machine, trim=bare, **self.run)
            if all(np.array_equal(getattr(model, f), getattr(self.model, f)) for f in _INERTIAL):
                self.trim, self.spec, self.model = bare, spec, model
        self.flags = int(self.model.opt.disableflags)  # before simulation._options_into, which each design gets
        sim._options_into(self.model)
        self.data = mujoco.MjData(self.model)  # scratch: statics and checks of one design at a time
        self.notes: list[str] = []
        friction = any(t.attr == "frictionloss" for v in twin.contract.variables for t in v.targets)
        self.kind = ("contacts" if _can_touch(self.model) else
                     "constraints" if friction or sim._has_constraints(self.model) else "plain")
        self.carry = twin.contract.rest_length == "equilibrium" and bool(np.any(self.model.opt.gravity))
        if self.carry:  # the worlds compile from this spec: it must hold the rest lengths that ran
            for e in twin.contract.elements:
                self.spec.tendon(e.name).springlength = list(self.model.tendon_lengthspring[self.model.tendon(e.name).id])
        self._ids: dict[tuple[str, str], int] = {}
        self._worlds: dict[int, Worlds] = {}
        self._free: list[mujoco.MjModel] = []  # design models done with: each write overwrites them whole
        # springlength -1 (the length at qpos0) is the compiler's to resolve, not mj_setConst's
        written = {n for (n, a) in twin.edits(design, machine).tendons if a == "springlength"}
        self.auto_length = [self._id("tendon", t.name) for t in self.spec.tendons
                            if t.springlength[0] == -1 and t.name not in written]
        self.fast = True  # until the check below
        self.fast = self._writer_agrees(design, machine)
        self.can_batch = self.fast and self._batchable()

    # -- one design in one compiled model ------------------------------------------------------------------
    def _id(self, kind: str, name: str) -> int:
        key = (kind, name)
        if key not in self._ids:
            obj = {"tendon": mujoco.mjtObj.mjOBJ_TENDON, "joint": mujoco.mjtObj.mjOBJ_JOINT,
                   "body": mujoco.mjtObj.mjOBJ_BODY, "site": mujoco.mjtObj.mjOBJ_SITE,
                   "geom": mujoco.mjtObj.mjOBJ_GEOM, "numeric": mujoco.mjtObj.mjOBJ_NUMERIC,
                   "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR}[kind]
            i = mujoco.mj_name2id(self.model, obj, name)
            if i < 0:
                raise KeyError(f"{kind} {name!r}")
            self._ids[key] = i
        return self._ids[key]

    def _write(self, m: mujoco.MjModel, e: Edits) -> None:
        """The edits into a copy of the base, as the compiler would have put them there."""
        for (name, attr), x in e.tendons.items():
            i = self._id("tendon", name)
            if attr == "springlength":
                m.tendon_lengthspring[i] = (x, x)
            else:
                getattr(m, f"tendon_{attr}")[i] = x
        for (name, attr), x in e.joints.items():
            j = self._id("joint", name)
            if attr == "stiffness":
                m.jnt_stiffness[j] = x
            else:
                dofs = np.flatnonzero(m.dof_jntid == j)
                getattr(m, f"dof_{attr}")[dofs] = x
        for name, mass in e.body_mass.items():
            m.body_mass[self._id("body", name)] = mass
        for name, pos in e.body_pos.items():
            m.body_pos[self._id("body", name)] = pos
        for name, pos in e.site_pos.items():
            m.site_pos[self._id("site", name)] = pos
        for name, friction in e.geom_friction.items():
            m.geom_friction[self._id("geom", name), 0] = friction
        i = self._id("actuator", self.twin.contract.spin_actuator)
        m.actuator_forcelimited[i] = e.drive[0]
        m.actuator_forcerange[i] = e.drive[1:]
        for name, value in e.numerics.items():
            i = self._id("numeric", name)
            m.numeric_data[m.numeric_adr[i]:m.numeric_adr[i] + len(value)] = value

    def design_model(self, design: Design, machine: Machine) -> mujoco.MjModel:
        """The compiled model of one design and machine, equal to TwinModel.compile's (checked)."""
        e = self.twin.edits(design, machine)  # the spec path's InputErrors, for the same designs
        moving = set(self.twin.contract.group_bodies) | ({self.twin.contract.cabinet}
                                                          if self.twin.contract.cabinet_free else set())
        if not self.fast or any(e.body_mass[b] < mujoco.mjMINVAL for b in e.body_mass if b in moving):
            # what the compiler would refuse, it refuses with its own message
            model = self.twin._built(design, machine, trim=self.trim, **self.run)[1]
            sim._options_into(model)
            return model
        m = self._free.pop() if self._free else copy.copy(self.model)
        self._write(m, e)
        mujoco.mj_setConst(m, self.data)
        if self.auto_length:
            mujoco.mj_resetData(m, self.data)
            mujoco.mj_kinematics(m, self.data)
            mujoco.mj_comPos(m, self.data)
            mujoco.mj_tendon(m, self.data)
            for i in self.auto_length:
                m.tendon_lengthspring[i] = self.data.ten_length[i]
        if self.carry:
            self.twin._carry_weight(m, self.data)
        self.twin._check_compiled(self.spec, m, machine, self.data)
        m.opt.disableflags = self.flags  # a design with friction keeps the solver the base may not need
        sim._options_into(m)
        return m

    def release(self, models: Sequence[mujoco.MjModel]) -> None:
        """Design models no longer needed, to be written over by later designs (a copy costs more)."""
        if self.fast:
            self._free.extend(models)

    def _writer_agrees(self, design: Design, machine: Machine) -> bool:
        """Whether writing a design into the compiled base gives what compiling its spec gives."""
        try:
            d, m = _perturbed(design, machine)
            want = self.twin._built(d, m, trim=self.trim, **self.run)[1]
        except TwinError as e:
            self.notes.append(f"the compiled-model writer could not be checked ({e}); designs are compiled "
                              "from the MJCF")
            return False
        sim._options_into(want)
        try:
            diff = differences(self.design_model(d, m), want)
        except (KeyError, ValueError, TwinError) as e:
            diff = [f"error {e}"]
        if diff:
            self.notes.append("writing designs into the compiled model differs from compiling them in "
                              f"{', '.join(diff[:4])}; designs are compiled from the MJCF, one per model")
        return not diff

    # -- many designs in one model --------------------------------------------------------------------------
    def _batchable(self) -> bool:
        m = self.model
        if mujoco.mj_stateSize(m, FULL) != 1 + m.nq + m.nv + m.na:
            self.notes.append("the model's state holds more than time, qpos, qvel and act: one world per model")
            return False
        if self.kind == "contacts" and self.contact_mask() is None:
            self.notes.append("contacts are filtered with more than one contype/conaffinity mask, so worlds "
                              "cannot be kept apart: one world per model")
            return False
        return True

    def contact_mask(self) -> int | None:
        """The one contype = conaffinity mask all colliding geoms share, else None."""
        m = self.model
        on = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        masks = {(int(a), int(b)) for a, b in zip(m.geom_contype[on], m.geom_conaffinity[on])}
        if len(masks) != 1:
            return None
        a, b = masks.pop()
        return a if a == b else None

    def worlds_max(self, options: sim.SimOptions) -> int:
        if not self.can_batch:
            return 1
        n = options.worlds or WORLDS[self.kind]
        return min(n, MAX_CONTACT_WORLDS) if self.kind == "contacts" else n

    def why_one(self, options: sim.SimOptions) -> list[str]:
        """Why a model that could batch runs one washer per model (the measured choice), if it does."""
        if self.can_batch and self.worlds_max(options) == 1 and not options.worlds:
            return [f"{self.kind}: one world per model, the measured fastest (engine.WORLDS; SimOptions(worlds=N) "
                    "batches anyway)"]
        return []

    def worlds(self, n: int) -> Worlds | None:
        """The model of n washers (built on first use), or None when it cannot be built (noted)."""
        if n not in self._worlds:
            try:
                self._worlds[n] = Worlds(self, n)
            except (ModelMismatch, ValueError) as e:
                self.notes.append(f"{n} washers in one model failed ({e}): one world per model")
                self.can_batch = False
                return None
        return self._worlds[n]


def _can_touch(model: mujoco.MjModel) -> bool:
    return bool(np.any((model.geom_contype[:, None] & model.geom_conaffinity[None, :]) != 0)) or model.npair > 0


def _base(twin: TwinModel, options: sim.SimOptions, detail: str, design: Design, machine: Machine) -> Base:
    """The model's base for these run options (built on first use, kept on the TwinModel)."""
    cache = twin.__dict__.setdefault("_engine_bases", {})
    key = (options.gravity, options.timestep_s, options.integrator, detail)
    if key not in cache:
        cache[key] = Base(twin, options, detail, design, machine)
    return cache[key]


def _copy_settings(src, dst) -> None:
    for a in dir(src):
        if a.startswith("_") or callable(getattr(src, a)):
            continue
        try:
            setattr(dst, a, getattr(src, a))
        except (AttributeError, TypeError, ValueError):
            pass  # read-only (the Worlds check below catches anything that matters)


class Worlds:
    """n washers of a base in one MjModel (prefixes w0_, w1_, ...), and where each world's parts are."""

    def __init__(self, base: Base, n: int):
        parent = mujoco.MjSpec()
        _copy_settings(base.spec.compiler, parent.compiler)
        _copy_settings(base.spec.option, parent.option)
        for i in range(n):
            child = base.spec.copy()
            if base.kind == "contacts":  # world i collides only with itself
                for g in child.geoms:
                    if g.contype or g.conaffinity:
                        g.contype = g.conaffinity = 1 << i
            parent.attach(child, prefix=f"w{i}_", frame=parent.worldbody.add_frame())
        self.n, self.base = n, base
        self.model = m = parent.compile()
        self._flags(m)
        self.data = mujoco.MjData(m)  # scratch for setConst and initial states (under lock)
        self.lock = threading.Lock()
        self._map(base.model, m, n)
        self._check(base.model)

    def _map(self, s: mujoco.MjModel, m: mujoco.MjModel, n: int) -> None:
        """Index arrays (n, count): world i's copy of each object of the single-washer model."""
        nb = s.nbody - 1
        self.body = np.array([[0] + [1 + i * nb + b for b in range(nb)] for i in range(n)], dtype=int)
        self.tendon = np.array([[i * s.ntendon + t for t in range(s.ntendon)] for i in range(n)], dtype=int)
        self.actuator = np.array([[i * s.nu + a for a in range(s.nu)] for i in range(n)], dtype=int)
        self.sensor = np.array([[i * s.nsensor + k for k in range(s.nsensor)] for i in range(n)], dtype=int)
        self.joint = np.array([_by_body(s.jnt_bodyid, m.jnt_bodyid, self.body[i], i, s.jnt_bodyid)
                               for i in range(n)], dtype=int).reshape(n, s.njnt)
        self.geom = np.array([_by_body(s.geom_bodyid, m.geom_bodyid, self.body[i], i, s.geom_bodyid)
                              for i in range(n)], dtype=int).reshape(n, s.ngeom)
        self.site = np.array([_by_body(s.site_bodyid, m.site_bodyid, self.body[i], i, s.site_bodyid)
                              for i in range(n)], dtype=int).reshape(n, s.nsite)
        self.qpos = np.array([_ranges(s.jnt_qposadr, m.jnt_qposadr[self.joint[i]], _sizes(s, "q")) for i in range(n)],
                             dtype=int).reshape(n, s.nq)
        self.dof = np.array([_ranges(s.jnt_dofadr, m.jnt_dofadr[self.joint[i]], _sizes(s, "v")) for i in range(n)],
                            dtype=int).reshape(n, s.nv)
        self.act = np.array([[m.actuator_actadr[self.actuator[i][a]] + k for a in range(s.nu)
                              for k in range(s.actuator_actnum[a])] for i in range(n)], dtype=int).reshape(n, s.na)
        self.sensordata = np.array([[m.sensor_adr[self.sensor[i][k]] + j for k in range(s.nsensor)
                                     for j in range(s.sensor_dim[k])] for i in range(n)], dtype=int).reshape(n, s.nsensordata)
        self.blocks = np.array_equal(self.sensordata, np.arange(self.sensordata.size).reshape(self.sensordata.shape))
        self.state = np.concatenate([np.zeros((n, 1), int), 1 + self.qpos, 1 + m.nq + self.dof,
                                     1 + m.nq + m.nv + self.act], axis=1)

    def _check(self, s: mujoco.MjModel) -> None:
        """Every world must be the base washer: names (prefixed) and values, object by object."""
        m = self.model
        kinds = [("body", self.body[:, 1:], np.arange(1, s.nbody)), ("joint", self.joint, np.arange(s.njnt)),
                 ("geom", self.geom, np.arange(s.ngeom)), ("site", self.site, np.arange(s.nsite)),
                 ("tendon", self.tendon, np.arange(s.ntendon)), ("actuator", self.actuator, np.arange(s.nu)),
                 ("sensor", self.sensor, np.arange(s.nsensor))]
        sizes = {"body": m.nbody - 1, "joint": m.njnt, "geom": m.ngeom, "site": m.nsite, "tendon": m.ntendon,
                 "actuator": m.nu, "sensor": m.nsensor}
        for kind, ids, own in kinds:
            if len(np.unique(ids)) != ids.size or (kind != "geom" and kind != "site" and ids.size != sizes[kind]):
                raise ModelMismatch(f"{kind}s of the worlds do not map one to one")
            for i in range(self.n):
                for a, b in zip(own, ids[i]):
                    name = getattr(s, kind)(int(a)).name
                    if name and getattr(m, kind)(int(b)).name != f"w{i}_{name}":
                        raise ModelMismatch(f"world {i}'s {kind} {name!r} is not where expected")
        for field, ids in (("body_mass", self.body[:, 1:]), ("body_pos", self.body[:, 1:]),
                           ("body_inertia", self.body[:, 1:]), ("body_subtreemass", self.body[:, 1:]),
                           ("jnt_axis", self.joint), ("dof_damping", self.dof), ("site_pos", self.site),
                           ("geom_size", self.geom), ("geom_friction", self.geom),
                           ("tendon_stiffness", self.tendon), ("tendon_lengthspring", self.tendon),
                           ("actuator_gainprm", self.actuator), ("qpos0", self.qpos), ("dof_M0", self.dof)):
            own = getattr(s, field)[1:] if field.startswith("body_") else getattr(s, field)
            if not np.array_equal(getattr(m, field)[ids], np.broadcast_to(own, ids.shape + own.shape[1:])):
                raise ModelMismatch(f"the worlds' {field} differ from the single washer's")

    def load(self, models: Sequence[mujoco.MjModel]) -> mujoco.MjModel:
        """A copy of the many-world model with each design's values in its world (world i: models[i])
        and the constants derived from them."""
        m = copy.copy(self.model)
        for field, ids in (("body_mass", self.body), ("body_pos", self.body), ("site_pos", self.site),
                           ("geom_friction", self.geom), ("tendon_stiffness", self.tendon),
                           ("tendon_damping", self.tendon), ("tendon_frictionloss", self.tendon),
                           ("tendon_lengthspring", self.tendon), ("jnt_stiffness", self.joint),
                           ("dof_damping", self.dof), ("dof_frictionloss", self.dof),
                           ("actuator_forcelimited", self.actuator), ("actuator_forcerange", self.actuator)):
            getattr(m, field)[ids] = np.array([getattr(x, field) for x in models])
        mujoco.mj_setConst(m, self.data)
        self._flags(m)
        return m

    def _flags(self, m: mujoco.MjModel) -> None:
        """The base's options (the solver skipped where nothing can make a constraint), and MuJoCo's
        auto-reset off: a world that blows up stops its model instead of resetting its neighbours."""
        m.opt.disableflags = self.base.flags
        sim._options_into(m)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)

    def initial_state(self, model: mujoco.MjModel, poses) -> np.ndarray:
        """The full physics state at rest: qpos0, each world moved to its rest pose where it has one."""
        mujoco.mj_resetData(model, self.data)
        for i, pose in enumerate(poses):
            if pose is not None:
                self.data.qpos[self.qpos[i]] = pose
        out = np.empty(mujoco.mj_stateSize(model, FULL))
        mujoco.mj_getState(model, self.data, out, FULL)
        return out

    def sensors(self, sens: np.ndarray, n: int, out: np.ndarray) -> np.ndarray:
        """out (n, nstep, nsensordata): the first n worlds' sensors from one model's (nstep, all)
        sensordata, world by world (contiguous: the post-processing's speed)."""
        if self.blocks:  # worlds' sensors lie in blocks, in order
            worlds = sens.reshape(sens.shape[0], self.n, -1)[:, :n]
        else:
            worlds = sens[:, self.sensordata[:n]]
        np.copyto(out, np.transpose(worlds, (1, 0, 2)))
        return out

    def states(self, state: np.ndarray, n: int, out: np.ndarray) -> np.ndarray:
        """out (n, nstep, nstate of one washer): the first n worlds' states, world by world."""
        np.copyto(out, np.transpose(state[:, self.state[:n]], (1, 0, 2)))
        return out

    def named(self, warnings: list[str], n: int) -> set[int]:
        """The worlds (of the first n) whose DOFs MuJoCo's instability warnings name."""
        out = set()
        for text in warnings:
            hit = _AT_DOF.search(text)
            if hit:
                worlds = np.flatnonzero((self.dof == int(hit.group(1))).any(axis=1))
                out |= {int(w) for w in worlds if w < n}
        return out


class ModelMismatch(Exception):
    """The many-world model does not hold copies of the single washer as expected."""


def _by_body(single_body, many_body, body_map, world, counts_from) -> list[int]:
    """Map objects listed per body (geoms, sites, joints): the k-th object of body b in the single
    model is the k-th of body_map[b] in the many-world one (on the world body: after the earlier
    worlds' objects)."""
    slots: dict[tuple[int, int], int] = {}
    seen: dict[int, int] = defaultdict(int)
    for o, b in enumerate(many_body):
        slots[int(b), seen[int(b)]] = o
        seen[int(b)] += 1
    on_world = int(np.sum(np.asarray(counts_from) == 0))
    out, mine = [], defaultdict(int)
    for b in single_body:
        k = mine[int(b)]
        mine[int(b)] += 1
        key = (int(body_map[int(b)]), k + (world * on_world if int(b) == 0 else 0))
        if key not in slots:
            raise ModelMismatch("an object of a world is missing")
        out.append(slots[key])
    return out


def _sizes(model: mujoco.MjModel, which: str) -> list[int]:
    free, ball = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
    q = {free: 7, ball: 4}
    v = {free: 6, ball: 3}
    return [(q if which == "q" else v).get(int(t), 1) for t in model.jnt_type]


def _ranges(single_adr, many_adr, sizes) -> list[int]:
    """qpos (or dof) indices of a world: each joint's block moved to its many-world address, in the
    single model's order."""
    n = sum(sizes)
    out = [0] * n
    for a, b, k in zip(single_adr, many_adr, sizes):
        for j in range(k):
            out[int(a) + j] = int(b) + j
    return out


# -- running a chunk -------------------------------------------------------------------------------------
@dataclasses.dataclass
class _Batch:
    """Designs of a chunk that ran in one model: their places in the chunk, their design models, and
    the many-world model's maps (None: each design in a model of its own)."""

    index: list[int]
    models: list[mujoco.MjModel]
    worlds: Worlds | None = None


class _Run:
    """One simulate/evaluate call: its base, time base and options; prepares, rolls and finishes chunks."""

    def __init__(self, twin: TwinModel, options: sim.SimOptions, detail: str, nstep: int, dt: float,
                 design: Design, machine: Machine):
        self.twin, self.options, self.detail = twin, options, detail
        self.base = _base(twin, options, detail, design, machine)
        self.nstep, self.dt = nstep, dt
        self.t = np.arange(nstep) * dt
        self.t_mid = (np.arange(nstep) + 0.5) * dt
        self.commands: dict[SpinProfile, np.ndarray] = {}
        self.settle = twin.contract.cabinet_free
        self.wmax = self.base.worlds_max(options)
        self._buffers: dict[tuple, list[np.ndarray]] = {}  # rollout outputs done with, by shape
        self._lock = threading.Lock()

    def buffer(self, shape: tuple) -> np.ndarray:
        """An array to roll out into: one given back (a fresh one costs its page faults), else new."""
        with self._lock:
            free = self._buffers.get(shape)
            return free.pop() if free else np.empty(shape)

    def give_back(self, arrays) -> None:
        """Arrays done with (a chunk's rollout outputs, or its trajectories' series): free for the next."""
        with self._lock:
            for array in arrays:
                self._buffers.setdefault(array.shape, []).append(array)

    def release(self, models) -> None:
        with self.base.lock:
            self.base.release(models)

    def prepare(self, ds, ms):
        """Design models and rest poses of a chunk (the spec path's InputError/ModelError, in order)."""
        with self.base.lock:
            models = [self.base.design_model(d, m) for d, m in zip(ds, ms)]
            poses = [self.twin.rest_pose(m, self.base.data) for m in models]
        return models, poses

    def roll(self, ps, models, poses, index=None):
        """Roll designs of a chunk (index: which; None: all), as many washers per model as pays;
        (batches, state, sensordata, warnings) of the one rollout call."""
        return self.stage(ps, models, poses, index)()

    def stage(self, ps, models, poses, index=None) -> Callable[[], tuple]:
        """Everything of roll but the rollout itself (models loaded, initial states, controls): what
        is left, a call that only rolls out (so another thread's Python does not hold it up)."""
        index = list(range(len(models))) if index is None else list(index)
        n, threads = len(index), self.options.threads()
        k = min(n, threads * -(-n // (threads * self.wmax)))  # models: a multiple of the threads
        per = -(-n // k)
        with self.base.lock:
            worlds = self.base.worlds(per) if per > 1 and self.base.can_batch else None
        if worlds is None:
            return functools.partial(self._alone, index, models, ps, poses)
        k = -(-n // per)
        spin = worlds.actuator[:, self.base.model.actuator(self.twin.contract.spin_actuator).id]
        batches, wmodels, states = [], [], []
        controls = np.zeros((k, self.nstep, worlds.model.nu))
        for b in range(k):
            mine = index[b * per:(b + 1) * per]
            fill = mine + [mine[-1]] * (per - len(mine))  # the last model is padded with repeats
            with worlds.lock:
                wm = worlds.load([models[i] for i in fill])
                states.append(worlds.initial_state(wm, [poses[i] for i in fill]))
            for slot, i in enumerate(fill):
                controls[b, :, spin[slot]] = sim.spin_control(models[i], ps[i], self.t_mid,
                                                              self.twin.contract.spin_actuator,
                                                              self.twin.contract.drum_joint)
            wmodels.append(wm)
            batches.append(_Batch(mine, [models[i] for i in mine], worlds))
        m = worlds.model
        out = (self.buffer((k, self.nstep, mujoco.mj_stateSize(m, FULL))), self.buffer((k, self.nstep, m.nsensordata)))
        state0 = np.array(states)

        def launch():
            with _ROLLOUTS:
                state, sens, warnings = sim._rollout(wmodels, state0, controls, threads, self.settle, out)
            return batches, state, sens, warnings

        return launch

    def _alone(self, index, models, ps, poses):
        """The designs each in its own model: the one-model-per-design rollout (MuJoCo's auto-reset on)."""
        mine = [models[i] for i in index]
        with _ROLLOUTS:
            state, sens, warnings = sim._rollout_chunk(mine, [ps[i] for i in index], self.options, self.nstep,
                                                       self.twin.contract, self.settle, [poses[i] for i in index])
        return [_Batch(index, mine)], state, sens, warnings

    def _array(self, shape: tuple, lend: list | None) -> np.ndarray:
        """An array for the trajectories to be views of: reused (and listed in lend) when the caller
        gives them up before the next chunk, else new."""
        if lend is None:
            return np.empty(shape)
        lend.append(self.buffer(shape))
        return lend[-1]

    def finish(self, ds, ms, ps, models, poses, rolled, lend: list | None = None) -> list[sim.Trajectory]:
        """The chunk's trajectories in order: world batches split per design; a model in which a world
        blew up has its culprits run alone and its other designs run again. lend: see _array."""
        out: list[sim.Trajectory | None] = [None] * len(ds)
        todo = [rolled]
        while todo:
            batches, state, sens, warnings = todo.pop(0)
            stalls = [not np.all(np.diff(state[b][:, 0]) > 0) for b in range(len(batches))]
            unexplained = bool(warnings) and not any(stalls)  # MuJoCo warned and no model shows where
            for b, batch in enumerate(batches):
                n = len(batch.index)
                if batch.worlds is None:
                    trajs = self._trajectories(ds, ms, ps, batch, poses, state, sens, warnings)
                    for i, tr in zip(batch.index, trajs):
                        out[i] = tr
                    continue
                w = batch.worlds
                st = w.states(state[b], n, self._array((n, self.nstep, w.state.shape[1]), lend))
                se = w.sensors(sens[b], n, self._array((n, self.nstep, w.sensordata.shape[1]), lend))
                st[:, :, 0] = self.t + self.dt  # the model's clock; a stall is the model's, judged here
                trajs = self._trajectories(ds, ms, ps, batch, poses, st, se, [])
                huge = np.max(np.abs(st[:, :, 1:]), axis=(1, 2), initial=0.0) > HUGE_STATE
                culprits = {slot for slot, tr in enumerate(trajs) if tr.status == "diverged" or huge[slot]}
                if stalls[b] or unexplained:
                    culprits |= w.named(warnings, n)
                    culprits = culprits or set(range(n))  # no culprit to be seen: every design alone
                elif not culprits or self.base.kind == "plain":  # worlds that share nothing stand as run
                    for i, tr in zip(batch.index, trajs):
                        out[i] = tr
                    continue
                todo.append(self._alone([batch.index[slot] for slot in sorted(culprits)], models, ps, poses))
                rest = [i for slot, i in enumerate(batch.index) if slot not in culprits]
                if rest:
                    todo.append(self.roll(ps, models, poses, rest))
        sim._check_steps(self.twin, out, models, ps, self.options)
        return out

    def _trajectories(self, ds, ms, ps, batch, poses, state, sens, warnings):
        index = batch.index
        return sim._trajectories(self.twin, [ds[i] for i in index], [ms[i] for i in index], [ps[i] for i in index],
                                 batch.models, [poses[i] for i in index], state, sens, warnings, self.t,
                                 self.commands, self.detail)


Chunk = tuple[Sequence[Design], Sequence[Machine], Sequence[SpinProfile]]


def chunks_of(designs, machines, profiles, size: int) -> Iterator[Chunk]:
    """Consecutive slices of size designs (with their machines and profiles)."""
    for start in range(0, len(designs), size):
        yield designs[start:start + size], machines[start:start + size], profiles[start:start + size]


def stream(twin: TwinModel, chunks: Iterable[Chunk], options: sim.SimOptions, detail: str = "full",
           reuse: bool = False) -> Iterator[list[sim.Trajectory]]:
    """Each chunk's trajectories, in order. A chunk is (designs, machines, profiles) of one length
    (simulation.broadcast_runs), at most options.chunk designs; chunks are taken as needed, so a
    sweep of any size stays in bounded memory (IN_FLIGHT chunks at a time).

    Three stages overlap: a worker thread prepares the chunk after next (its design models: Python),
    another rolls out the next one (the rollout releases the GIL), and this thread post-processes
    the current one (and the caller uses it), so the rollout threads run back to back.

    reuse: the caller is done with a chunk's trajectories when it asks for the next one, so their
    arrays serve again (fresh ones would cost page faults every chunk)."""
    runs: dict[int, _Run] = {}  # by steps per run: one time base each

    def prepare(chunk):
        ds, ms, ps = (list(x) for x in chunk)
        dt = options.timestep(twin)
        nstep = int(round(ps[0].duration_s / dt)) + 1
        if nstep not in runs:
            runs[nstep] = _Run(twin, options, detail, nstep, dt, ds[0], ms[0])
        run = runs[nstep]
        models, poses = run.prepare(ds, ms)
        return run, ds, ms, ps, models, poses, run.stage(ps, models, poses)

    def roll(prepared):
        run, ds, ms, ps, models, poses, launch = prepared
        return run, ds, ms, ps, models, poses, launch()

    def finish(rolled):
        run, ds, ms, ps, models, poses, results = rolled
        lend = [] if reuse else None
        trajs = run.finish(ds, ms, ps, models, poses, results, lend)
        run.release(models)
        if results[0][0].worlds is not None:  # the trajectories hold copies of these, not views
            run.give_back(results[1:3])
        return trajs, run, lend

    def finished(rolled):
        trajs, run, lend = finish(rolled)
        yield trajs
        if lend:
            run.give_back(lend)

    chunks = iter(c for c in chunks if len(c[0]))
    ahead = [c for c in (next(chunks, None), next(chunks, None)) if c is not None]
    if len(ahead) < 2:  # one chunk: nothing to overlap, no threads to start
        for chunk in ahead:
            yield from finished(roll(prepare(chunk)))
        return
    chunks = itertools.chain(ahead, chunks)
    with (concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="twin-prepare") as preparing,
          concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="twin-rollout") as rolling):
        queue: collections.deque = collections.deque()

        def feed() -> None:
            chunk = next(chunks, None)
            if chunk is not None:
                prepared = preparing.submit(prepare, chunk)
                queue.append(rolling.submit(lambda: roll(prepared.result())))

        try:
            for _ in range(IN_FLIGHT):
                feed()
            while queue:
                rolled = queue.popleft().result()
                feed()
                yield from finished(rolled)
        finally:
            for future in queue:
                future.cancel()


def simulate(twin: TwinModel, designs, machines, profiles, options: sim.SimOptions,
             progress: Callable[[int], None] | None = None) -> list[sim.Trajectory]:
    """simulation.simulate on this engine (inputs already broadcast): every trajectory, complete."""
    out: list[sim.Trajectory] = []
    for trajs in stream(twin, chunks_of(designs, machines, profiles, options.chunk), options, "full"):
        out += trajs
        if progress:
            progress(len(trajs))
    return out
