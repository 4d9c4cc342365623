"""The design writer: one compiled base per model and run options, each design's values written
into a copy of it (mj_setConst after), checked once against the spec path."""

from __future__ import annotations

import copy
import functools
import threading
import weakref
from collections.abc import Sequence

import mujoco
import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError, TwinError
from twin.core.machine import Machine
from twin.model.admissible import offset_acts
from twin.model.design_table import DesignTable
from twin.model.twin_model import Edits, TwinModel
from twin.model.writer import integral_layout
from twin.sim.engine.trim import FULL, MAX_CONTACT_WORLDS, WORLDS, can_touch, geoms_idle, metric_sensors, trim
from twin.sim.engine.worlds import ModelMismatch, Worlds
from twin.sim.options import SimOptions, has_constraints, options_into


INERTIAL = ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_subtreemass", "dof_M0",
             "body_invweight0", "dof_invweight0", "tendon_invweight0", "actuator_acc0", "tendon_length0")


@functools.cache
def _public_names(kind: type) -> tuple[str, ...]:
    """The public attribute names of a model class (dir() of an MjModel costs more than the compare)."""
    return tuple(f for f in dir(kind) if not f.startswith("_"))


def _model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {f: v for f in _public_names(type(model)) if isinstance(v := getattr(model, f, None), np.ndarray)}


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    """Equal shape and values, NaN equal to NaN (identical bytes first: the common case, 10x cheaper)."""
    if x.shape != y.shape:
        return False
    if x.dtype == y.dtype and x.tobytes() == y.tobytes():
        return True
    return bool(np.array_equal(x, y, equal_nan=x.dtype.kind == "f"))


def differences(a: mujoco.MjModel, b: mujoco.MjModel) -> list[str]:
    """The MjModel arrays and options in which two models differ (bit for bit, NaN equal to NaN)."""
    out = []
    x, y = _model_arrays(a), _model_arrays(b)
    for f in sorted(set(x) | set(y)):
        if f not in x or f not in y or not _same(x[f], y[f]):
            out.append(f)
    for f in ("timestep", "integrator", "disableflags", "enableflags", "gravity", "cone", "solver",
              "iterations", "tolerance", "impratio", "jacobian"):
        if not np.array_equal(np.asarray(getattr(a.opt, f)), np.asarray(getattr(b.opt, f))):
            out.append(f"opt.{f}")
    return out


def perturbed(design: Design, machine: Machine, offset: bool = True) -> tuple[Design, Machine]:
    """A design and machine near the given ones with every value changed (the writer's self-check),
    the unbalance moved towards the drum's middle; offset: whether to move it along the drum axis too
    (False where the offset cannot act, twin.model.admissible.offset_acts: the model refuses a change)."""
    n = max(1, len(design.names))
    d = Design.of(design.names, [v * (1 + 1e-3 * (k + 1) / n) if v else 1e-3 * (k + 1) / n
                                 for k, v in enumerate(design.as_tuple())])
    m = machine.replace(group_mass_kg=machine.group_mass_kg * 1.001,
                        unbalance_mass_kg=machine.unbalance_mass_kg * 1.002,
                        unbalance_radius_m=machine.unbalance_radius_m * 0.997,
                        unbalance_angle_rad=machine.unbalance_angle_rad + 0.01,
                        unbalance_offset_m=machine.unbalance_offset_m + (
                            (1e-3 if machine.unbalance_offset_m <= 0 else -1e-3) if offset else 0.0),
                        machine_mass_kg=machine.machine_mass_kg * 1.001, friction=machine.friction * 1.01,
                        motor_torque_limit_Nm=machine.motor_torque_limit_Nm * 1.01,  # inf stays inf
                        speed_kp_Nms=machine.speed_kp_Nms * 1.01, speed_ki_Nm=machine.speed_ki_Nm * 1.01)  # 0 stays 0
    return d, m


class Base:
    """One model under one set of run options: compiled through the spec path once, then written into."""

    def __init__(self, twin: TwinModel, options: SimOptions, detail: str, design: Design, machine: Machine):
        # a proxy: the cache of bases (BASES) is keyed weakly by the model, so a base must not keep it alive
        self.twin, self.detail = weakref.proxy(twin), detail
        self.run = dict(gravity=options.gravity, timestep_s=options.timestep_s, integrator=options.integrator)
        self.lock = threading.Lock()  # the scratch data serves one design at a time
        sensors = metric_sensors(twin) if detail == "metrics" else None
        self.trim = functools.partial(trim, sensors=sensors)
        self.integral = integral_layout(twin.drawn, machine)  # the PI drive's integral actuator is in the layout
        self.spec, self.model = twin.build(design, machine, trim=self.trim, **self.run)
        if geoms_idle(self.model):  # geoms cost kinematics every step: leave them out, masses unchanged
            bare = functools.partial(trim, sensors=sensors, geoms=True)
            spec, model = twin.build(design, machine, trim=bare, **self.run)
            if all(np.array_equal(getattr(model, f), getattr(self.model, f)) for f in INERTIAL):
                self.trim, self.spec, self.model = bare, spec, model
        self.flags = int(self.model.opt.disableflags)  # before options_into, which each design gets
        options_into(self.model)
        self.data = mujoco.MjData(self.model)  # scratch: statics and checks of one design at a time
        self.notes: list[str] = []
        friction = any(t.attr == "frictionloss" for v in twin.contract.variables for t in v.targets)
        self.kind = ("contacts" if can_touch(self.model) else
                     "constraints" if friction or has_constraints(self.model) else "plain")
        self.carry = twin.contract.rest_length == "equilibrium" and bool(np.any(self.model.opt.gravity))
        if self.carry:  # the worlds compile from this spec: it must hold the rest lengths that ran
            for e in twin.contract.elements:
                self.spec.tendon(e.name).springlength = list(self.model.tendon_lengthspring[self.model.tendon(e.name).id])
        self.table = DesignTable(self.model)  # where each written value lives in the base (and its copies)
        self._worlds: dict[int, Worlds] = {}
        self._free: list[mujoco.MjModel] = []  # design models done with: each write overwrites them whole
        # springlength -1 (the length at qpos0) is the compiler's to resolve, not mj_setConst's
        written = set(twin.edits(design, machine).of("tendon", "springlength"))
        self.auto_length = [self._tendon(t.name) for t in self.spec.tendons
                            if t.springlength[0] == -1 and t.name not in written]
        self.fast = True  # until the check below
        self.fast = self._writer_agrees(design, machine)
        self.can_batch = self.fast and self._batchable()

    # -- one design in one compiled model ------------------------------------------------------------------
    def _tendon(self, name: str) -> int:
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_TENDON, name)
        if i < 0:
            raise KeyError(f"tendon {name!r}")
        return i

    def _write(self, m: mujoco.MjModel, e: Edits) -> None:
        """The edits into a copy of the base, as the compiler would have put them there (the design table)."""
        self.table.write(m, e.writes)

    def design_model(self, design: Design, machine: Machine) -> mujoco.MjModel:
        """The compiled model of one design and machine, equal to TwinModel.compile's (checked)."""
        e = self.twin.edits(design, machine)  # the spec path's InputErrors, for the same designs
        if (e.integral is not None) != self.integral:
            raise InputError("the machines of one run must all have, or all lack, integral action in the drive's "
                             "speed loop (speed_ki_Nm > 0: a model with the PI drive's integral actuator); run them "
                             "in separate calls")
        moving = set(self.twin.contract.group_bodies) | ({self.twin.contract.cabinet}
                                                          if self.twin.contract.cabinet_free else set())
        masses = e.of("body", "mass")
        if not self.fast or any(masses[b] < mujoco.mjMINVAL for b in masses if b in moving):
            # what the compiler would refuse, it refuses with its own message
            model = self.twin.build(design, machine, trim=self.trim, **self.run)[1]
            options_into(model)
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
            self.twin.carry_weight(m, self.data)
        self.twin.check_compiled(self.spec, m, machine, self.data, edits=e, table=self.table)
        m.opt.disableflags = self.flags  # a design with friction keeps the solver the base may not need
        options_into(m)
        return m

    def release(self, models: Sequence[mujoco.MjModel]) -> None:
        """Design models no longer needed, to be written over by later designs (a copy costs more)."""
        if self.fast:
            self._free.extend(models)

    def _writer_agrees(self, design: Design, machine: Machine) -> bool:
        """Whether writing a design into the compiled base gives what compiling its spec gives."""
        try:
            d, m = perturbed(design, machine, offset_acts(self.twin))
            want = self.twin.build(d, m, trim=self.trim, **self.run)[1]
        except TwinError as e:
            self.notes.append(f"the compiled-model writer could not be checked ({e}); designs are compiled "
                              "from the MJCF")
            return False
        options_into(want)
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

    def worlds_max(self, options: SimOptions) -> int:
        if not self.can_batch:
            return 1
        n = options.worlds or WORLDS[self.kind]
        return min(n, MAX_CONTACT_WORLDS) if self.kind == "contacts" else n

    def why_one(self, options: SimOptions) -> list[str]:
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


# The engine's compiled bases, per model and run options: they live as long as their TwinModel (a model
# that is dropped takes its bases with it) and never travel with it (a pickled model rebuilds them).
BASES: weakref.WeakKeyDictionary[TwinModel, dict[tuple, Base]] = weakref.WeakKeyDictionary()
_BASES_LOCK = threading.Lock()


def base_for(twin: TwinModel, options: SimOptions, detail: str, design: Design, machine: Machine) -> Base:
    """The model's base for these run options (built on first use, kept in BASES while the model lives)."""
    key = (options.gravity, options.timestep_s, options.integrator, detail, integral_layout(twin.drawn, machine))
    with _BASES_LOCK:
        cache = BASES.setdefault(twin, {})
        if key not in cache:
            cache[key] = Base(twin, options, detail, design, machine)
        return cache[key]
