"""Headless batched simulation: many (design, machine) pairs in one multi-threaded mujoco.rollout."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence

import mujoco
import numpy as np
from mujoco import rollout

from twin import names
from twin.design import Design
from twin.errors import InputError
from twin.machine import Machine
from twin.model import TwinModel
from twin.profiles import SpinProfile

INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
# A tub that leaves the cabinet by this much, or a drum that misses its command by this much,
# has diverged (an explicit integrator can blow up without MuJoCo noticing: API_NOTES 1.6).
DIVERGED_EXCURSION_M = 0.5
DIVERGED_SPIN_ERROR = 0.5  # fraction of the profile's top speed (plus 10 rad/s)


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """Integrator settings (chosen by the convergence study in scripts/convergence.py)."""

    timestep_s: float = 0.005
    integrator: str = "rk4"
    gravity: bool = False
    nthread: int | None = None  # None: all cores
    chunk: int = 64  # designs per rollout call (bounds memory)

    def __post_init__(self):
        if self.integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {self.integrator!r}; expected one of {', '.join(INTEGRATORS)}")
        if not (self.timestep_s > 0):
            raise InputError(f"timestep must be > 0 s, got {self.timestep_s!r}")
        if self.chunk < 1:
            raise InputError(f"chunk must be >= 1, got {self.chunk!r}")

    def threads(self) -> int:
        return max(1, self.nthread or os.cpu_count() or 1)


@dataclasses.dataclass
class Trajectory:
    """One simulated run, sampled every timestep from t = 0 to the profile's duration.

    x, z: tub centre displacement from equilibrium (m); angle (rad) and spin (rad/s) of the drum;
    acc: accelerometer on the tub (m/s^2, site frame, includes gravity when it is on);
    tension: axial force of each element (N, > 0 pulls), in `elements` order;
    force: the force the suspension puts on the cabinet, dynamic part, world (x, z) (N).
    """

    design: Design
    machine: Machine
    profile: SpinProfile
    t: np.ndarray
    x: np.ndarray
    z: np.ndarray
    angle: np.ndarray
    spin: np.ndarray
    spin_command: np.ndarray
    acc: np.ndarray
    tension: np.ndarray
    force: np.ndarray
    status: str = "ok"
    message: str = ""
    elements: tuple[str, ...] = names.ELEMENTS
    extra: dict = dataclasses.field(default_factory=dict)  # 3D / floor series: tub_quat, cabinet_pos, ...

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def f_hor(self) -> np.ndarray:
        """Horizontal force on the cabinet (N, +x)."""
        return self.force[:, 0]

    @property
    def f_ver(self) -> np.ndarray:
        """Vertical force on the cabinet (N), positive downward (pressing the cabinet on the floor)."""
        return -self.force[:, 1]


def _broadcast(designs, machines):
    designs = list(designs)
    machines = list(machines)
    if len(designs) == 1 and len(machines) > 1:
        designs = designs * len(machines)
    if len(machines) == 1 and len(designs) > 1:
        machines = machines * len(designs)
    if len(designs) != len(machines):
        raise InputError(f"got {len(designs)} designs and {len(machines)} machines; give one or the same number")
    return designs, machines


def profiles_for(profile: SpinProfile | Sequence[SpinProfile] | None, n: int) -> list[SpinProfile]:
    """One profile per (design, machine) pair: a single profile (None: the paper's ramp) is shared.

    A list gives each pair its own drive (e.g. a fitted ramp time constant); all must share
    duration_s so the batch has one time base.
    """
    if profile is None or isinstance(profile, SpinProfile):
        return [profile or SpinProfile()] * n
    profiles = list(profile)
    if len(profiles) == 1:
        profiles = profiles * n
    if len(profiles) != n:
        raise InputError(f"got {len(profiles)} profiles for {n} designs; give one or the same number")
    if len({p.duration_s for p in profiles}) > 1:
        raise InputError("profiles simulated together must share duration_s")
    return profiles


def broadcast_runs(designs, machines, profile) -> tuple[list, list, list[SpinProfile]]:
    """Designs, machines and profiles of equal length: any of them given once is repeated."""
    designs, machines = _broadcast(designs, machines)
    if not (profile is None or isinstance(profile, SpinProfile)) and len(designs) == 1 and len(profile) > 1:
        designs, machines = designs * len(profile), machines * len(profile)
    return designs, machines, profiles_for(profile, len(designs))


def spin_control(model: mujoco.MjModel, profile: SpinProfile, t_mid: np.ndarray,
                 actuator: str = names.SPIN_ACTUATOR, joint: str = names.DRUM_JOINT) -> np.ndarray:
    """Velocity-servo command with inertia feed-forward, so the drum follows the profile closely.

    A velocity actuator gives torque kv (u - w); with u = w_cmd + I w_cmd' / kv the servo supplies
    the torque the drum's spin inertia I needs and only corrects the small remainder.
    """
    a = model.actuator(actuator)
    kv = float(a.gainprm[0])
    if kv <= 0 or not np.isclose(a.biasprm[2], -kv):
        raise InputError(f"actuator {actuator!r} must be a velocity servo (kv > 0)")
    dof = model.jnt_dofadr[model.joint(joint).id]
    inertia = float(model.dof_M0[dof])
    return profile.omega(t_mid) + inertia * profile.domega(t_mid) / kv


def _has_constraints(model: mujoco.MjModel) -> bool:
    """Whether anything can ever make a contact or constraint (a floor, limits, equalities)."""
    can_touch = bool(np.any((model.geom_contype[:, None] & model.geom_conaffinity[None, :]) != 0))
    return (can_touch or model.npair > 0 or model.neq > 0 or bool(np.any(model.jnt_limited))
            or bool(np.any(model.tendon_limited)))


def _options_into(model: mujoco.MjModel, options: SimOptions) -> None:
    model.opt.timestep = options.timestep_s
    model.opt.integrator = INTEGRATORS[options.integrator]
    if not _has_constraints(model):  # skip collision and the constraint solver: a 20 % saving
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)


def build_models(twin: TwinModel, designs: Sequence[Design], machines: Sequence[Machine],
                 options: SimOptions) -> list[mujoco.MjModel]:
    models = []
    for d, m in zip(designs, machines):
        mm = twin.compile(d, m, gravity=options.gravity)
        _options_into(mm, options)
        models.append(mm)
    return models


class _Slices:
    """sensordata column ranges by sensor name, resolved once per chunk (all models share a layout)."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model

    def __call__(self, sens: np.ndarray, name: str) -> np.ndarray:
        i = self.model.sensor(name).id
        adr, dim = self.model.sensor_adr[i], self.model.sensor_dim[i]
        out = sens[..., adr:adr + dim]
        return out[..., 0] if dim == 1 else out


def _tensions(models: Sequence[mujoco.MjModel], sens: np.ndarray, get: _Slices, elements) -> np.ndarray:
    """Axial force of each element (N), (nbatch, nstep, nelement), from its length and rate sensors
    (MuJoCo has no passive tendon force output: API_NOTES 1.5)."""
    ids = [models[0].tendon(e.name).id for e in elements]
    k = np.array([m.tendon_stiffness[ids] for m in models])[:, None, :]
    kp = np.array([m.tendon_stiffnesspoly[ids] for m in models])[:, None, :, :]
    c = np.array([m.tendon_damping[ids] for m in models])[:, None, :]
    cp = np.array([m.tendon_dampingpoly[ids] for m in models])[:, None, :, :]
    lo, hi = (np.array([m.tendon_lengthspring[ids, j] for m in models])[:, None, :] for j in (0, 1))
    length = np.stack([get(sens, e.sensors["length"]) for e in elements], axis=-1)
    rate = np.stack([get(sens, e.sensors["velocity"]) for e in elements], axis=-1)
    x = np.where(length > hi, length - hi, np.where(length < lo, length - lo, 0.0))
    out = k * x + c * rate
    if kp.any():
        out += kp[..., 0] * x**2 + kp[..., 1] * x**3
    if cp.any():
        out += cp[..., 0] * rate * np.abs(rate) + cp[..., 1] * rate**3
    return out


def _cabinet_force(sens: np.ndarray, tension: np.ndarray, get: _Slices, elements) -> np.ndarray:
    """Force of all elements on the cabinet, world (x, z) (N): each pulls its anchor towards the tub."""
    total = 0.0
    for j, e in enumerate(elements):
        d = get(sens, e.sensors["tub_pos"]) - get(sens, e.sensors["cabinet_pos"])
        total = total + tension[..., j, None] * d / np.sqrt(np.einsum("...i,...i->...", d, d))[..., None]
    return total[..., [0, 2]]


SETTLE_S = 1.0  # a model with contacts rests this long (drum still) before t = 0


def _rollout_chunk(models, profiles, options, nstep, contract, settle: bool):
    nthread = options.threads()
    m0 = models[0]
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty((len(models), mujoco.mj_stateSize(m0, full)))
    for i, m in enumerate(models):
        d = mujoco.MjData(m)
        mujoco.mj_getState(m, d, state0[i], full)
    dt = options.timestep_s
    t_mid = (np.arange(nstep) + 0.5) * dt
    spin_index = m0.actuator(contract.spin_actuator).id
    control = np.zeros((len(models), nstep, m0.nu))
    for i, m in enumerate(models):
        control[i, :, spin_index] = spin_control(m, profiles[i], t_mid, contract.spin_actuator,
                                                 contract.drum_joint)
    datas = [mujoco.MjData(m0) for _ in range(min(nthread, len(models)))]
    warnings: list[str] = []
    mujoco.set_mju_user_warning(warnings.append)
    try:
        with rollout.Rollout(nthread=len(datas) if len(datas) > 1 else 0) as r:
            if settle:  # let the feet find the floor with the drum still, then start the clock
                nsettle = int(round(SETTLE_S / dt))
                settled, _ = r.rollout(models, datas, state0, np.zeros((len(models), nsettle, m0.nu)))
                state0 = settled[:, -1].copy()
                state0[:, 0] = 0.0  # time
            state, sens = r.rollout(models, datas, state0, control)
    finally:
        mujoco.set_mju_user_warning(None)
    return state, sens, warnings


def _extra_series(get: _Slices, sens: np.ndarray, model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {}
    wanted = [names.SENSOR_TUB_QUAT, "tub_front_pos", "tub_rear_pos", names.SENSOR_CABINET_POS]
    wanted += [model.sensor(i).name for i in range(model.nsensor) if model.sensor(i).name.startswith("foot_")]
    for name in wanted:
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name) >= 0:
            out[name] = get(sens, name)
    return out


def simulate(twin: TwinModel, designs: Sequence[Design] | Design | None = None,
             machines: Sequence[Machine] | Machine | None = None,
             profile: SpinProfile | Sequence[SpinProfile] | None = None, options: SimOptions | None = None,
             progress: Callable[[int], None] | None = None) -> list[Trajectory]:
    """Simulate every (design, machine) pair through the spin profile; one list entry per pair.

    A single design or machine is broadcast against a list of the other. Designs run in chunks of
    options.chunk, each chunk one mujoco.rollout over all threads. progress(n) is called after
    each chunk with the number of designs just finished. profile may also be a list, one per pair
    (see profiles_for).
    """
    options = options or SimOptions()
    designs = [twin.design] if designs is None else [designs] if isinstance(designs, Design) else designs
    machines = [twin.machine] if machines is None else [machines] if isinstance(machines, Machine) else machines
    designs, machines, profiles = broadcast_runs(designs, machines, profile)
    if not profiles:
        return []
    nstep = int(round(profiles[0].duration_s / options.timestep_s)) + 1
    t = np.arange(nstep) * options.timestep_s
    commands: dict[SpinProfile, np.ndarray] = {}  # omega(t) per distinct profile
    out: list[Trajectory] = []
    for start in range(0, len(designs), options.chunk):
        ds, ms = designs[start:start + options.chunk], machines[start:start + options.chunk]
        ps = profiles[start:start + options.chunk]
        for p in ps:
            if p not in commands:
                commands[p] = p.omega(t)
        w_cmd = np.array([commands[p] for p in ps])
        spin_limit = DIVERGED_SPIN_ERROR * np.max(w_cmd, axis=1) + 10.0
        models = build_models(twin, ds, ms, options)
        contract = twin.contract
        state, sens, warnings = _rollout_chunk(models, ps, options, nstep, contract,
                                               settle=_has_constraints(models[0]))
        get = _Slices(models[0])
        pos = get(sens, names.SENSOR_TUB_POS)
        extra = _extra_series(get, sens, models[0])
        if names.SENSOR_CABINET_POS in extra:  # suspension travel: the tub relative to the cabinet
            pos = pos - extra[names.SENSOR_CABINET_POS]
        pos = pos - pos[:, :1]
        spin = get(sens, names.SENSOR_DRUM_SPEED)
        angle = get(sens, names.SENSOR_DRUM_ANGLE)
        acc = get(sens, names.SENSOR_TUB_ACC)
        tension = _tensions(models, sens, get, contract.elements)
        force = _cabinet_force(sens, tension, get, contract.elements)
        force = force - force[:, :1]
        reset = ~np.all(np.diff(state[:, :, 0], axis=1) > 0, axis=1)
        finite = np.all(np.isfinite(sens), axis=(1, 2)) & np.all(np.isfinite(state), axis=(1, 2))
        excursion = np.max(np.abs(pos), axis=(1, 2))
        spin_error = np.max(np.abs(spin - w_cmd), axis=1)
        for i, (d, m) in enumerate(zip(ds, ms)):
            status, message = "ok", ""
            if reset[i]:
                status, message = "diverged", "MuJoCo reset an unstable simulation" + (
                    f" ({warnings[0]})" if warnings else "")
            elif not finite[i]:
                status, message = "diverged", "non-finite state"
            elif excursion[i] > DIVERGED_EXCURSION_M:
                status, message = "diverged", f"tub excursion above {DIVERGED_EXCURSION_M} m"
            elif spin_error[i] > spin_limit[i]:
                status, message = "diverged", "drum speed left its command (integrator unstable)"
            out.append(Trajectory(design=d, machine=m, profile=ps[i], t=t, x=pos[i, :, 0], z=pos[i, :, 2],
                                  angle=angle[i] + m.unbalance_angle_rad, spin=spin[i], spin_command=commands[ps[i]],
                                  acc=acc[i], tension=tension[i], force=force[i], status=status, message=message,
                                  elements=contract.element_names, extra={k: v[i] for k, v in extra.items()}))
        if progress:
            progress(len(ds))
    return out
