"""What makes a run trusted: the divergence and speed bounds, the validated step envelope, and the
half-step check.

A run MuJoCo reset, with a non-finite state, a tub that leaves the cabinet or a drum that leaves
its command wildly is `diverged`; a drum that misses its spin profile by more than SPEED_TOLERANCE
is `speed_not_reached` (twin.sim.trajectories applies these); a run whose step lies outside the
envelope the convergence study validated is repeated at half the step (check_steps, with the
runner that ran it) and is `step_not_converged` when the two disagree by more than STEP_TOLERANCE.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from twin.core.design import Design
from twin.core.machine import Machine
from twin.core.metrics import peak
from twin.core.profiles import SpinProfile
from twin.core.trajectory import Trajectory
from twin.model.twin_model import INTEGRATORS, TwinModel
from twin.core.errors import InputError
from twin.sim.options import SimOptions, has_friction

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
# Semi-active dampers add two numbers: control = dt / tau_s (the response-time filter's step) and
# damping = sum over the tendons of their largest viscous coefficient (a controlled damper's on
# state) x dt / m. At the corners (tau_s 5 ms and two dampers at 2000 N s/m on 40 kg at 5 ms: 1.0
# and 0.5) RK4 is within 0.37 % of the reference on every measure (scripts/semiactive_study.py
# --convergence, the cases of tests/test_semiactive.py).
ENVELOPE = {"rk4": {"spin": 0.50, "servo": 1.5, "suspension": 0.17, "control": 1.0, "damping": 0.5}}
# scripts/friction_convergence.py: within 3 % of ideal Coulomb friction (worst 1.9 %) on 6 designs.
FRICTION_ENVELOPE = {"rk4": {"timestep_s": 0.0005, "solref_s": (0.002, 0.002)},
                     "implicitfast": {"timestep_s": 0.00025, "solref_s": (0.001, 0.002)}}

# A runner: (twin, designs, machines, profiles, options) of one length -> their trajectories, in order.
Runner = Callable[[TwinModel, Sequence[Design], Sequence[Machine], Sequence[SpinProfile], SimOptions], list[Trajectory]]


def step_numbers(model: mujoco.MjModel, profile: SpinProfile, twin: TwinModel) -> dict[str, float]:
    """The run's dimensionless step sizes (see ENVELOPE)."""
    dt = float(model.opt.timestep)
    c = twin.contract
    a = model.actuator(c.spin_actuator)
    dof = model.jnt_dofadr[model.joint(c.drum_joint).id]
    top = float(np.max(np.abs(profile.omega(np.linspace(0.0, profile.duration_s, 4001)))))
    group = sum(float(model.body_mass[model.body(b).id]) for b in c.group_bodies)
    k = float(np.sum(model.tendon_stiffness)) + float(np.sum(model.jnt_stiffness))
    c_max = model.tendon_damping.astype(float).copy()
    tau = math.inf
    if c.control is not None:
        for d in c.control.dampers:
            i = model.actuator(c.control.actuator(d)).id
            c_max[model.tendon(d).id] += max(0.0, -float(model.actuator_gainprm[i, 2]))
            tau = min(tau, float(model.actuator_dynprm[i, 0]))
    return {"spin": top * dt, "servo": float(a.gainprm[0]) * float(a.gear[0]) ** 2 * dt / float(model.dof_M0[dof]),
            "suspension": math.sqrt(max(k, 0.0) / group) * dt, "control": dt / tau,
            "damping": float(np.sum(c_max)) * dt / group}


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


def friction_parts(twin: TwinModel, model: mujoco.MjModel) -> tuple[list[int], list[int]]:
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
    tendons, dofs = friction_parts(twin, model)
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
    if has_friction(model) or friction_parts(twin, model) != ([], []):
        env = FRICTION_ENVELOPE.get(name)
        return env["timestep_s"] if env else None
    env = ENVELOPE.get(name)
    if env is None:
        return None
    numbers = step_numbers(model, profile, twin)
    dt = float(model.opt.timestep) * min(env[k] / numbers[k] for k in env if numbers[k] > 0)
    exponent = math.floor(math.log10(dt))  # rounded down to 1, 2 or 5 times a power of ten
    return max(f * 10.0 ** exponent for f in (1, 2, 5) if f * 10.0 ** exponent <= dt)


def servo_too_coarse(model: mujoco.MjModel, profile: SpinProfile, twin: TwinModel) -> str:
    """Why the step cannot hold the spin servo (its number above the validated one), or ''."""
    name = next(n for n, v in INTEGRATORS.items() if int(v) == int(model.opt.integrator))
    limit = ENVELOPE.get(name, {}).get("servo")
    servo = step_numbers(model, profile, twin)["servo"]
    return f"the servo number kv gear^2 dt / I = {servo:.3g} exceeds {limit:g} ({name})" \
        if limit is not None and servo > limit * (1 + 1e-9) else ""


def check_measures(t: np.ndarray, x: np.ndarray, z: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Extremes of x and z, their amplitude over the last 15 % of the run, and the force peaks, each
    refined as the metrics refine them: what the step check compares between a run and its
    half-step repeat."""
    late = t >= 0.85 * t[-1]
    run = np.ones(len(t), bool)
    out = []
    for y in (x, z):
        out += [peak(t, y, run, +1), peak(t, y, run, -1), (peak(t, y, late, +1) - peak(t, y, late, -1)) / 2]
    out += [peak(t, np.abs(force[:, 0]), run, +1), peak(t, np.abs(force[:, 1]), run, +1)]
    return np.array(out)


def check_steps(twin: TwinModel, trajs: list[Trajectory], models, profiles, options: SimOptions,
                runner: Runner) -> None:
    """Repeat at half the step, with the runner that ran them, the ok runs outside the validated
    envelope (or all, with always); a run its repeat disagrees with is step_not_converged."""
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
    again = runner(twin, [trajs[i].design for i, _ in todo], [trajs[i].machine for i, _ in todo],
                     [profiles[i] for i, _ in todo], half)
    for (i, why), fine in zip(todo, again):
        tr = trajs[i]
        check = {"reason": why, "timestep_s": dt, "half_step_s": dt / 2, "tolerance": STEP_TOLERANCE}
        if not fine.ok:
            tr.status = "step_not_converged"
            tr.message = f"the half-step repeat (dt = {dt / 2:g} s) did not finish cleanly ({fine.status})"
            check["difference"] = float("nan")
        else:
            a = check_measures(tr.t, tr.x, tr.z, tr.force)
            b = check_measures(fine.t[::2], fine.x[::2], fine.z[::2], fine.force[::2])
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
