"""Headless batched simulation: many (design, machine) pairs in one multi-threaded mujoco.rollout.

Each run is checked before it is trusted: a run MuJoCo reset, with a non-finite state, a tub that
leaves the cabinet or a drum that leaves its command wildly is `diverged`; a drum that misses its
spin profile by more than SPEED_TOLERANCE is `speed_not_reached`; a run whose step lies outside
the envelope the convergence study validated is repeated at half the step and is
`step_not_converged` when the two disagree by more than STEP_TOLERANCE.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence

import mujoco
import numpy as np
from mujoco import rollout

from twin.sim import forces

from twin.core import names
from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.model.twin_model import INTEGRATORS, TwinModel
from twin.core.profiles import RPM, SpinProfile
from twin.core.trajectory import Trajectory

# A tub that leaves the cabinet by this much, or a drum that misses its command by more than its
# top speed (plus 10 rad/s), has diverged (an explicit integrator can blow up without MuJoCo noticing).
DIVERGED_EXCURSION_M = 0.5
DIVERGED_SPIN_ERROR = 1.0
# A drum further than this from its command at any time has not followed its profile: 1 % of the
# top speed plus 0.5 rad/s (the servo's own lag stays below 0.1 rad/s on the shipped models).
SPEED_TOLERANCE = (0.01, 0.5)
# The step check: measures of a run and of its half-step repeat must agree to this (relative).
STEP_TOLERANCE = 0.005
# Where the convergence study (scripts/convergence.py) found every measure within 0.5 % of the
# independent reference, as dimensionless step sizes: spin = top drum speed x dt, servo = kv gear^2
# dt / I (the drum's spin inertia), suspension = sqrt(sum k / m) x dt (springs over group mass).
# Models with friction (frictionloss) are validated separately (scripts/friction_convergence.py):
# the integrator, the step and the friction's solref time constant.
# Every study run at or below these numbers was within 0.225 % (270 runs: 9 designs x 2 machines x
# 900/1200/1400 rpm x 5 steps); the smallest spin number that erred more was 0.502 (1200 rpm at 4 ms,
# 0.71 %, a lightly damped design). Only RK4 is validated this way: implicitfast and Euler damp
# numerically in proportion to the step, which a lightly damped suspension feels more than the
# study's designs, so their runs are checked.
ENVELOPE = {"rk4": {"spin": 0.50, "servo": 1.5, "suspension": 0.17}}
# scripts/friction_convergence.py: within 3 % of ideal Coulomb friction (worst 1.9 %) on 6 designs.
FRICTION_ENVELOPE = {"rk4": {"timestep_s": 0.0005, "solref_s": (0.002, 0.002)},
                     "implicitfast": {"timestep_s": 0.00025, "solref_s": (0.001, 0.002)}}
CHECK_STEP = ("auto", "always", "never")
ENGINES = ("worlds", "models")  # twin.sim.engine (many washers per MjModel), or one compiled model per design


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """How to integrate. None takes the model's own <option> (timestep, integrator, gravity).

    check_step: auto (repeat at half the step only outside the validated envelope), always, never.
    engine: worlds (twin.sim.engine: designs written into compiled models, many per MjModel) or models
    (one model compiled from the MJCF per design); both give the same results. worlds: washers per
    MjModel (None: twin.sim.engine's measured choice).
    """

    timestep_s: float | None = None
    integrator: str | None = None
    gravity: bool | None = None
    nthread: int | None = None  # None: all cores
    chunk: int = 64  # designs per rollout call (bounds memory)
    check_step: str = "auto"
    engine: str = "worlds"
    worlds: int | None = None

    def __post_init__(self):
        if self.integrator is not None and self.integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {self.integrator!r}; expected one of {', '.join(INTEGRATORS)}")
        if self.timestep_s is not None and not (self.timestep_s > 0 and math.isfinite(self.timestep_s)):
            raise InputError(f"timestep must be > 0 s, got {self.timestep_s!r}")
        if self.chunk < 1:
            raise InputError(f"chunk must be >= 1, got {self.chunk!r}")
        if self.check_step not in CHECK_STEP:
            raise InputError(f"check_step must be one of {', '.join(CHECK_STEP)}, got {self.check_step!r}")
        if self.engine not in ENGINES:
            raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.worlds is not None and self.worlds < 1:
            raise InputError(f"worlds must be >= 1, got {self.worlds!r}")

    def threads(self) -> int:
        return max(1, self.nthread or os.cpu_count() or 1)

    def timestep(self, twin: TwinModel) -> float:
        return self.timestep_s if self.timestep_s is not None else twin.options.timestep_s

    def integrator_of(self, twin: TwinModel) -> str:
        return self.integrator if self.integrator is not None else twin.options.integrator

    def describe(self, twin: TwinModel) -> dict:
        """What a run used (for JSON and sweep sidecars)."""
        g = twin.gravity_vector(self.gravity)
        return {"name": self.integrator_of(twin), "timestep_s": self.timestep(twin), "gravity": bool(np.any(g)),
                "gravity_m_s2": [float(x) for x in g], "check_step": self.check_step}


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

    A velocity actuator of gear g gives the drum a torque g kv (u - g w); with
    u = g w_cmd + I w_cmd' / (g kv) the servo supplies the torque the drum's spin inertia I needs
    and only corrects the small remainder.
    """
    a = model.actuator(actuator)
    kv, gear = float(a.gainprm[0]), float(a.gear[0])
    if kv <= 0 or not np.isclose(a.biasprm[2], -kv):
        raise InputError(f"actuator {actuator!r} must be a velocity servo (kv > 0)")
    dof = model.jnt_dofadr[model.joint(joint).id]
    inertia = float(model.dof_M0[dof])
    return gear * profile.omega(t_mid) + inertia * profile.domega(t_mid) / (gear * kv)


def has_friction(model: mujoco.MjModel) -> bool:
    return bool(np.any(model.tendon_frictionloss > 0) or np.any(model.dof_frictionloss > 0))


def _has_constraints(model: mujoco.MjModel) -> bool:
    """Whether anything can ever make a constraint: contacts, limits, equalities or friction loss."""
    can_touch = bool(np.any((model.geom_contype[:, None] & model.geom_conaffinity[None, :]) != 0))
    return (can_touch or model.npair > 0 or model.neq > 0 or bool(np.any(model.jnt_limited))
            or bool(np.any(model.tendon_limited)) or has_friction(model))


def _options_into(model: mujoco.MjModel) -> None:
    if not _has_constraints(model):  # skip collision and the constraint solver: a 20 % saving
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)


def build_models(twin: TwinModel, designs: Sequence[Design], machines: Sequence[Machine],
                 options: SimOptions) -> list[mujoco.MjModel]:
    models = []
    for d, m in zip(designs, machines):
        mm = twin.compile(d, m, gravity=options.gravity, timestep_s=options.timestep_s,
                          integrator=options.integrator)
        _options_into(mm)
        models.append(mm)
    return models


# -- the step envelope ---------------------------------------------------------------------------------------
def step_numbers(model: mujoco.MjModel, profile: SpinProfile, twin: TwinModel) -> dict[str, float]:
    """The run's dimensionless step sizes (see ENVELOPE)."""
    dt = float(model.opt.timestep)
    c = twin.contract
    a = model.actuator(c.spin_actuator)
    dof = model.jnt_dofadr[model.joint(c.drum_joint).id]
    top = float(np.max(np.abs(profile.omega(np.linspace(0.0, profile.duration_s, 4001)))))
    group = sum(float(model.body_mass[model.body(b).id]) for b in c.group_bodies)
    k = float(np.sum(model.tendon_stiffness)) + float(np.sum(model.jnt_stiffness))
    return {"spin": top * dt, "servo": float(a.gainprm[0]) * float(a.gear[0]) ** 2 * dt / float(model.dof_M0[dof]),
            "suspension": math.sqrt(max(k, 0.0) / group) * dt}


def in_envelope(model: mujoco.MjModel, profile: SpinProfile, twin: TwinModel) -> tuple[bool, str]:
    """Whether the run's step lies where a convergence study validated it; (inside, why not)."""
    name = next(n for n, v in INTEGRATORS.items() if int(v) == int(model.opt.integrator))
    dt = float(model.opt.timestep)
    if has_friction(model):
        env = FRICTION_ENVELOPE.get(name)
        solref = np.concatenate([model.tendon_solref_fri[:, 0][model.tendon_frictionloss > 0],
                                 model.dof_solref[:, 0][model.dof_frictionloss > 0]])
        if env is None:
            return False, f"friction loss is validated with {', '.join(FRICTION_ENVELOPE)} only, not {name}"
        if dt > env["timestep_s"] * (1 + 1e-9):
            return False, f"friction loss is validated at dt <= {env['timestep_s']:g} s ({name}), not {dt:g} s"
        lo, hi = env["solref_s"]
        if np.any(solref > hi * (1 + 1e-9)) or np.any(solref < lo * (1 - 1e-9)):
            return False, (f"friction loss is validated with solreffriction time constants of {lo:g} to {hi:g} s "
                           f"({name}), got {', '.join(f'{s:g}' for s in np.unique(solref))}")
        return True, ""  # within the friction study's 3 % (its own envelope, which covers the run)
    env = ENVELOPE.get(name)
    if env is None:
        return False, f"no convergence study covers the {name} integrator"
    numbers = step_numbers(model, profile, twin)
    over = [f"{k} {numbers[k]:.3g} > {env[k]:g}" for k in env if numbers[k] > env[k] * (1 + 1e-9)]
    if over:
        return False, f"{name} at dt = {dt:g} s is outside the validated envelope ({', '.join(over)})"
    return True, ""


DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)  # MuJoCo's, the friction study's


def _friction_parts(twin: TwinModel, model: mujoco.MjModel) -> tuple[list[int], list[int]]:
    """Tendons and DOFs that carry friction loss in this model or in a design (a frictionloss variable)."""
    tendons = {int(i) for i in np.flatnonzero(model.tendon_frictionloss > 0)}
    dofs = {int(i) for i in np.flatnonzero(model.dof_frictionloss > 0)}
    for v in twin.contract.variables:
        for t in v.targets:
            if t.attr == "frictionloss" and t.kind == "tendon":
                tendons.add(model.tendon(t.element).id)
            elif t.attr == "frictionloss":
                dofs |= {int(d) for d in np.flatnonzero(model.dof_jntid == model.joint(t.element).id)}
    return sorted(tendons), sorted(dofs)


def friction_envelope_text() -> str:
    return " or ".join(f"{n} at timestep <= {e['timestep_s']:g} s with solreffriction "
                       f"\"{e['solref_s'][1]:g} 1\"" for n, e in FRICTION_ENVELOPE.items())


def check_friction_settings(twin: TwinModel, model: mujoco.MjModel, options: SimOptions) -> None:
    """Refuse, before it runs, friction loss outside what scripts/friction_convergence.py validated
    in what the half-step repeat cannot see: the integrator, the solref (its time constant and a
    damping ratio of 1) and the solimp. A soft solref errs by 10-15 % at any step, so repeating the
    run at half the step would pass it. (A step above the envelope is checked by that repeat.)
    check_step "never" runs unchecked (the friction study itself)."""
    if options.check_step == "never":
        return
    tendons, dofs = _friction_parts(twin, model)
    if not tendons and not dofs:
        return
    name = next(n for n, v in INTEGRATORS.items() if int(v) == int(model.opt.integrator))
    env = FRICTION_ENVELOPE.get(name)
    if env is None:
        raise InputError(f"friction loss is validated only with {friction_envelope_text()}, not with the {name} "
                         "integrator: set the integrator and timestep to one of those")
    lo, hi = env["solref_s"]
    parts = [(f"tendon {model.tendon(i).name or i}", model.tendon_solref_fri[i], model.tendon_solimp_fri[i])
             for i in tendons]
    parts += [(f"joint {model.joint(int(model.dof_jntid[d])).name or int(model.dof_jntid[d])}", model.dof_solref[d],
               model.dof_solimp[d]) for d in dofs]
    soft = [f"{what} solreffriction \"{ref[0]:g} {ref[1]:g}\"" for what, ref, _ in dict.fromkeys(
        (w, tuple(r), tuple(i)) for w, r, i in parts) if not (lo * (1 - 1e-9) <= ref[0] <= hi * (1 + 1e-9)
                                                          and ref[1] == 1.0)]
    if soft:
        span = f"{hi:g} s" if lo == hi else f"{lo:g} to {hi:g} s"
        raise InputError(f"friction loss with {name} is validated with a solreffriction time constant of {span} "
                         f"and damping ratio 1, not {', '.join(soft)} (MuJoCo's default 0.02 s is 12 % off Coulomb "
                         f"friction at any step): write solreffriction=\"{hi:g} 1\" on them")
    odd = [f"{what} solimpfriction \"{' '.join(f'{x:g}' for x in imp)}\"" for what, _, imp in parts
           if not np.allclose(imp, DEFAULT_SOLIMP, rtol=1e-12, atol=0)]
    if odd:
        raise InputError(f"friction loss is validated with MuJoCo's default solimpfriction "
                         f"\"{' '.join(f'{x:g}' for x in DEFAULT_SOLIMP)}\", not {', '.join(odd)}: remove it")


def validated_step(model: mujoco.MjModel, profile: SpinProfile, twin: TwinModel,
                   integrator: str | None = None) -> float | None:
    """The largest timestep inside the validated envelope for this run with its integrator (or the one
    named), rounded down to 1, 2 or 5 times a power of ten; None where no study covers it."""
    name = integrator or next(n for n, v in INTEGRATORS.items() if int(v) == int(model.opt.integrator))
    if has_friction(model) or _friction_parts(twin, model) != ([], []):
        env = FRICTION_ENVELOPE.get(name)
        return env["timestep_s"] if env else None
    env = ENVELOPE.get(name)
    if env is None:
        return None
    numbers = step_numbers(model, profile, twin)
    dt = float(model.opt.timestep) * min(env[k] / numbers[k] for k in env if numbers[k] > 0)
    exponent = math.floor(math.log10(dt))  # rounded down to 1, 2 or 5 times a power of ten
    return max(f * 10.0 ** exponent for f in (1, 2, 5) if f * 10.0 ** exponent <= dt)


def _servo_too_coarse(model: mujoco.MjModel, profile: SpinProfile, twin: TwinModel) -> str:
    """Why the step cannot hold the spin servo (its number above the validated one), or ''."""
    name = next(n for n, v in INTEGRATORS.items() if int(v) == int(model.opt.integrator))
    limit = ENVELOPE.get(name, {}).get("servo")
    servo = step_numbers(model, profile, twin)["servo"]
    return f"the servo number kv gear^2 dt / I = {servo:.3g} exceeds {limit:g} ({name})" \
        if limit is not None and servo > limit * (1 + 1e-9) else ""


def _check_measures(t: np.ndarray, x: np.ndarray, z: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Extremes of x and z, their amplitude over the last 15 % of the run, and the force peaks, each
    refined as the metrics refine them: what the step check compares between a run and its
    half-step repeat."""
    from twin.core.metrics import _peak

    late = t >= 0.85 * t[-1]
    run = np.ones(len(t), bool)
    out = []
    for y in (x, z):
        out += [_peak(t, y, run, +1), _peak(t, y, run, -1), (_peak(t, y, late, +1) - _peak(t, y, late, -1)) / 2]
    out += [_peak(t, np.abs(force[:, 0]), run, +1), _peak(t, np.abs(force[:, 1]), run, +1)]
    return np.array(out)


# -- rollout -----------------------------------------------------------------------------------------------
SETTLE_S = 1.0  # a cabinet on feet rests this long (drum still) before t = 0


def _rollout_chunk(models, profiles, options, nstep, contract, settle: bool, poses):
    m0 = models[0]
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty((len(models), mujoco.mj_stateSize(m0, full)))
    for i, m in enumerate(models):
        d = mujoco.MjData(m)
        if poses[i] is not None:
            d.qpos[:] = poses[i]
        mujoco.mj_getState(m, d, state0[i], full)
    dt = float(m0.opt.timestep)
    t_mid = (np.arange(nstep) + 0.5) * dt
    spin_index = m0.actuator(contract.spin_actuator).id
    control = np.zeros((len(models), nstep, m0.nu))
    for i, m in enumerate(models):
        control[i, :, spin_index] = spin_control(m, profiles[i], t_mid, contract.spin_actuator,
                                                 contract.drum_joint)
    return _rollout(models, state0, control, options.threads(), settle)


def _rollout(models, state0: np.ndarray, control: np.ndarray, nthread: int, settle: bool, out=(None, None)):
    """One mujoco.rollout over the models on nthread threads (after a settle with the drum still,
    if asked); (state, sensordata, MuJoCo's warnings). out: arrays to write state and sensordata
    into (None: new ones)."""
    m0 = models[0]
    dt = float(m0.opt.timestep)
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
            state, sens = r.rollout(models, datas, state0, control, state=out[0], sensordata=out[1])
    finally:
        mujoco.set_mju_user_warning(None)
    return state, sens, warnings


def _extra_series(get: forces.Slices, sens: np.ndarray, model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {}
    wanted = [names.SENSOR_TUB_QUAT, "tub_front_pos", "tub_rear_pos", names.SENSOR_CABINET_POS]
    wanted += [model.sensor(i).name for i in range(model.nsensor) if model.sensor(i).name.startswith("foot_")]
    for name in wanted:
        if get.has(name):
            out[name] = get(sens, name)
    return out


def _tub_axes(model: mujoco.MjModel, twin: TwinModel) -> np.ndarray:
    """World directions the tub translates along (its slide axes; x, y, z for a free tub)."""
    tub = model.body(twin.contract.tub).id
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    axes = []
    for j in range(model.njnt):
        if model.jnt_bodyid[j] != tub:
            continue
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            return np.eye(3)
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE):
            axes.append(data.xaxis[j])
    return np.array(axes).reshape(-1, 3)


def _friction_separable(model: mujoco.MjModel, twin: TwinModel) -> bool:
    """Friction tensions can be told apart only when friction elements are the group's only
    non-passive coupling and the tub only translates."""
    c = twin.contract
    tub = model.body(c.tub).id
    tub_j = [j for j in range(model.njnt) if model.jnt_bodyid[j] == tub]
    others = (model.neq > 0 or any(model.jnt_limited[j] for j in tub_j)
              or any(model.dof_frictionloss[model.jnt_dofadr[j]] > 0 for j in tub_j)
              or any(model.jnt_stiffness[j] > 0 or model.dof_damping[model.jnt_dofadr[j]] > 0 for j in tub_j)
              or any(model.tendon_limited[model.tendon(e.name).id] for e in c.elements))
    return not (others or c.tub_rotates)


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
    if options.engine == "worlds":
        from twin.sim import engine

        return engine.simulate(twin, designs, machines, profiles, options, progress)
    dt = options.timestep(twin)
    nstep = int(round(profiles[0].duration_s / dt)) + 1
    t = np.arange(nstep) * dt
    commands: dict[SpinProfile, np.ndarray] = {}  # omega(t) per distinct profile
    out: list[Trajectory] = []
    contract = twin.contract
    for start in range(0, len(designs), options.chunk):
        ds, ms = designs[start:start + options.chunk], machines[start:start + options.chunk]
        ps = profiles[start:start + options.chunk]
        models = build_models(twin, ds, ms, options)
        if start == 0:
            check_friction_settings(twin, models[0], options)
        poses = [twin.rest_pose(m) for m in models]
        state, sens, warnings = _rollout_chunk(models, ps, options, nstep, contract,
                                               settle=contract.cabinet_free, poses=poses)
        out += _trajectories(twin, ds, ms, ps, models, poses, state, sens, warnings, t, commands)
        _check_steps(twin, out[start:], models, ps, options)
        if progress:
            progress(len(ds))
    return out


def _trajectories(twin: TwinModel, ds, ms, ps, models, poses, state: np.ndarray, sens: np.ndarray,
                  warnings: list[str], t: np.ndarray, commands: dict, detail: str = "full") -> list[Trajectory]:
    """The checked trajectories of one chunk from its rollout (state and sensors per design, in the
    layout of its model). detail "metrics" leaves out what no metric reads: the accelerometer and
    the tensions (the models then need not have their sensors)."""
    for p in ps:
        if p not in commands:
            commands[p] = p.omega(t)
    w_cmd = np.array([commands[p] for p in ps])
    top = np.max(np.abs(w_cmd), axis=1)
    contract = twin.contract
    get = forces.Slices(models[0])
    pos = get(sens, names.SENSOR_TUB_POS)
    extra = _extra_series(get, sens, models[0])
    if names.SENSOR_CABINET_POS in extra:  # suspension travel: the tub relative to the cabinet
        pos = pos - extra[names.SENSOR_CABINET_POS]
    pos = pos - pos[:, :1]
    spin = get(sens, names.SENSOR_DRUM_SPEED)
    angle = get(sens, names.SENSOR_DRUM_ANGLE)
    force3 = forces.cabinet_force(models, sens, get, contract.group_bodies)
    if detail == "full":
        acc = get(sens, names.SENSOR_TUB_ACC)
        tension, note = _tensions(twin, models, sens, get, force3)
    else:
        acc = tension = np.empty(sens.shape[:2] + (0,))
        note = "not computed (metrics only)"
    force = force3[..., [0, 2]]
    reset = ~np.all(np.diff(state[:, :, 0], axis=1) > 0, axis=1)
    finite = np.all(np.isfinite(sens), axis=(1, 2)) & np.all(np.isfinite(state), axis=(1, 2))
    excursion = np.max(np.abs(pos), axis=(1, 2))
    spin_error = np.max(np.abs(spin - w_cmd), axis=1)
    out = []
    for i, (d, m) in enumerate(zip(ds, ms)):
        status, message = "ok", ""
        limit = SPEED_TOLERANCE[0] * top[i] + SPEED_TOLERANCE[1]
        if reset[i]:
            status, message = "diverged", "MuJoCo reset an unstable simulation" + (
                f" ({warnings[0]})" if warnings else "")
        elif not finite[i]:
            status, message = "diverged", "non-finite state"
        elif excursion[i] > DIVERGED_EXCURSION_M:
            status, message = "diverged", f"tub excursion above {DIVERGED_EXCURSION_M} m"
        elif spin_error[i] > DIVERGED_SPIN_ERROR * top[i] + 10.0:
            status, message = "diverged", "drum speed left its command (integrator unstable)"
        elif spin_error[i] > limit and (servo := _servo_too_coarse(models[i], ps[i], twin)):
            status = "step_not_converged"
            message = (f"the drum missed its spin profile by up to {spin_error[i] / RPM:.1f} rpm, and {servo}: "
                       f"the step is too coarse for the spin servo; use a smaller --dt")
        elif spin_error[i] > limit:
            k = int(np.argmax(np.abs(spin[i] - w_cmd[i])))
            status = "speed_not_reached"
            message = (f"the drum missed its spin profile by up to {spin_error[i] / RPM:.1f} rpm (at t = {t[k]:.2f} s: "
                       f"{spin[i, k] / RPM:.1f} rpm for {w_cmd[i, k] / RPM:.1f}); it reached "
                       f"{np.max(spin[i]) / RPM:.1f} rpm of {top[i] / RPM:.1f} (bound "
                       f"{limit / RPM:.1f} rpm; " + (f"the motor's torque limit is {m.motor_torque_limit_Nm:g} N m)"
                                                    if m.torque_limited else
                                                    "check the spin actuator's ctrlrange, forcerange and gear)"))
        out.append(Trajectory(design=d, machine=m, profile=ps[i], t=t, x=pos[i, :, 0], z=pos[i, :, 2],
                              angle=angle[i] + m.unbalance_angle_rad, spin=spin[i], spin_command=commands[ps[i]],
                              acc=acc[i], tension=tension[i], force=force[i], status=status, message=message,
                              elements=contract.element_names, extra={k: v[i] for k, v in extra.items()},
                              spin_error_max=float(spin_error[i]),
                              rest_offset=_offset(twin, models[i], poses[i]), tension_note=note))
    return out


def _tensions(twin: TwinModel, models, sens: np.ndarray, get: forces.Slices, force3: np.ndarray):
    """Each element's tension (nbatch, nstep, nelement) and a note of what it includes."""
    contract = twin.contract
    tension = forces.passive_tensions(models, sens, get, contract.elements)
    note = "spring and viscous force"
    fric = np.array([models[0].tendon_frictionloss[models[0].tendon(e.name).id] > 0 for e in contract.elements])
    if fric.any():
        recovered = None
        if _friction_separable(models[0], twin):
            units = forces.directions(sens, get, contract.elements)
            weight = np.array([[sum(m.body_mass[m.body(b).id] for b in contract.group_bodies)] for m in models])
            on_group = -force3 - weight[:, :, None] * np.array([m.opt.gravity for m in models])[:, None, :]
            recovered = forces.friction_tensions(on_group, tension, units, fric, _tub_axes(models[0], twin))
        if recovered is not None:
            tension = tension.copy()
            tension[..., fric] += recovered
            note = "spring, viscous and friction force (friction recovered from the cabinet force)"
        else:
            note = "spring and viscous force only: the friction elements' share cannot be told apart here"
    return tension, note


def _offset(twin: TwinModel, model: mujoco.MjModel, pose) -> tuple[float, ...]:
    from twin.model.statics import sag

    return sag(model, pose, model.body(twin.contract.tub).id)


def _check_steps(twin: TwinModel, trajs: list[Trajectory], models, profiles, options: SimOptions) -> None:
    """Repeat at half the step the ok runs outside the validated envelope (or all, with always)."""
    if options.check_step == "never":
        return
    todo = []
    for i, (tr, m, p) in enumerate(zip(trajs, models, profiles)):
        inside, why = in_envelope(m, p, twin)
        if tr.ok and (options.check_step == "always" or not inside):
            todo.append((i, why or "check_step always"))
    if not todo:
        return
    dt = float(models[0].opt.timestep)
    half = dataclasses.replace(options, timestep_s=dt / 2, check_step="never")
    again = simulate(twin, [trajs[i].design for i, _ in todo], [trajs[i].machine for i, _ in todo],
                     [profiles[i] for i, _ in todo], half)
    for (i, why), fine in zip(todo, again):
        tr = trajs[i]
        check = {"reason": why, "timestep_s": dt, "half_step_s": dt / 2, "tolerance": STEP_TOLERANCE}
        if not fine.ok:
            tr.status = "step_not_converged"
            tr.message = f"the half-step repeat (dt = {dt / 2:g} s) did not finish cleanly ({fine.status})"
            check["difference"] = float("nan")
        else:
            a = _check_measures(tr.t, tr.x, tr.z, tr.force)
            b = _check_measures(fine.t[::2], fine.x[::2], fine.z[::2], fine.force[::2])
            scale = np.array([max(abs(a[0]), abs(a[1]))] * 3 + [max(abs(a[3]), abs(a[4]))] * 3
                             + [max(a[6], a[7])] * 2)
            diff = float(np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0)))
            check["difference"] = diff
            if diff > STEP_TOLERANCE:
                tr.status = "step_not_converged"
                ok = validated_step(models[i], profiles[i], twin)
                rk4 = validated_step(models[i], profiles[i], twin, "rk4")
                fix = (f"a timestep <= {ok:g} s (validated)" if ok is not None and ok < dt else
                       f"one of: {friction_envelope_text()}" if has_friction(models[i]) else
                       f"the rk4 integrator at a timestep <= {rk4:g} s (validated)")
                tr.message = (f"{why}; the run and its half-step repeat differ by {100 * diff:.2g} % (more than "
                              f"{100 * STEP_TOLERANCE:g} %): use {fix}")
        tr.step_check = check
