"""The drive's torque on the drum: what the spin actuator (and a PI drive's integral actuator) apply,
as a drive measures it. The one definition of the motor torque: a trajectory's drive_torque and the
FMU's motor_torque_true are both step_torque's.

The spin actuator is a velocity servo on the drum hinge (twin.sim.rollout.spin_control gives its
command u, held over each step); MuJoCo applies the force kv (u - g w) (g the gear, w the hinge's
speed), clipped to the actuator's forcerange where it has one, and the drum feels that force times
g. Within a step the force falls as the drum speeds up under the held command: the servo's time
constant J / (kv g^2) (J the drum's effective inertia, 1 / the hinge's inverse-inertia entry, with
what turns with it and against it) is shorter than the shipped models' step (3.5 ms on washer2d
against 5 ms), so the force at an instant is not what the drum got over the step.

The torque of sample k is the force's mean over the step that ends there, as the integrator applies
it: with the load on the drum taken as constant over the step, its speed follows the servo's linear
law, w_k+1 - w_inf = R (w_k - w_inf), R the integrator's factor at z = -kv g^2 dt / J (RK4's
1 + z + z^2/2 + z^3/6 + z^4/24, Euler's 1 + z, the implicit integrators' 1 / (1 - z): they take
the actuator's velocity term implicitly), and the mean force is kv (u - w_eff) with
w_eff = w_inf + (w_k - w_k+1) / (kv g^2 dt / J). That is what a drive that averages its current over
each sample period reads, and what the drum's momentum shows: on washer2d's ramp from 90 to 150 rpm
the torque less J w' and the unbalance's load is 0.14 % of J w' at RK4's 5 ms (0.01 % at 2.5 ms);
on the plateau within 0.02 N m (tests/test_unbalance.py holds it against an independent solution).
A PI drive's integral term (twin.model.drive_loop) changes slowly over a step: it is part of the
load the servo's law takes as constant, and its own mean is the mean of its force at the step's two
ends (integral_force); the sum is clipped to the drum hinge's actuatorfrcrange where it has one.
Sample 0 has no step before it: its force at that instant. An instantaneous force (instant_torque)
reads up to 28 % high on a ramp against this mean.
"""

from __future__ import annotations

import mujoco
import numpy as np

from twin.core.profiles import SpinProfile
from twin.sim.rollout import integral_actuator, integral_command, spin_control

IMPLICIT = (int(mujoco.mjtIntegrator.mjINT_IMPLICIT), int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST))


def step_factor(integrator: int, z: float) -> float:
    """R: how the integrator carries a linear decay w' = (z / dt) w over one step."""
    if int(integrator) == int(mujoco.mjtIntegrator.mjINT_RK4):
        return 1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24
    if int(integrator) in IMPLICIT:
        return 1 / (1 - z)
    return 1 + z


def _clip(force, model: mujoco.MjModel, actuator: int):
    if model.actuator_forcelimited[actuator]:
        lo, hi = model.actuator_forcerange[actuator]
        return np.clip(force, lo, hi)
    return force


def integral_force(model: mujoco.MjModel, act, hinge_angle) -> np.ndarray:
    """A PI drive's integral actuator's force (its own units: times its gear for the drum's torque) at
    its activation act and the drum hinge's angle (rad): kp (act - g theta), clipped to its forcerange
    (MuJoCo's actuator_force); 0 in a model without one."""
    i = integral_actuator(model)
    if i is None:
        return np.zeros(np.shape(hinge_angle))
    kp, g = float(model.actuator_gainprm[i, 0]), float(model.actuator_gear[i, 0])
    return _clip(kp * (np.asarray(act, float) - g * np.asarray(hinge_angle, float)), model, i)


def _total(torque, model: mujoco.MjModel, joint: str):
    j = model.joint(joint).id
    if model.jnt_actfrclimited[j]:
        lo, hi = model.jnt_actfrcrange[j]
        return np.clip(torque, lo, hi)
    return torque


def step_torque(model: mujoco.MjModel, actuator: str, joint: str, u, w0, w1, f0=0.0, f1=0.0) -> np.ndarray:
    """The drive's mean torque on the drum (N m) over steps of the model's timestep: the servo's command
    u held over each, the hinge's speed w0 at its start and w1 at its end (rad/s), and a PI drive's
    integral force (integral_force) f0 and f1 there (the module's law). Arrays of any one shape."""
    a = model.actuator(actuator)
    kv, gear = float(a.gainprm[0]), float(a.gear[0])
    dt = float(model.opt.timestep)
    w0, w1 = np.asarray(w0, float), np.asarray(w1, float)
    dof = model.jnt_dofadr[model.joint(joint).id]
    rate = kv * gear * gear * float(model.dof_invweight0[dof]) * dt
    factor = step_factor(model.opt.integrator, -rate)
    w_inf = (w1 - factor * w0) / (1 - factor)
    w_eff = w_inf + (w0 - w1) / rate
    servo = _clip(kv * (np.asarray(u, float) - gear * w_eff), model, a.id)
    return _total(gear * (servo + 0.5 * (np.asarray(f0, float) + np.asarray(f1, float))), model, joint)


def instant_torque(model: mujoco.MjModel, actuator: str, joint: str, u, w, f=0.0) -> np.ndarray:
    """The drive's torque on the drum (N m) at an instant: the servo's command u, the hinge's speed w,
    a PI drive's integral force f there (each actuator's force clipped, then their sum)."""
    a = model.actuator(actuator)
    kv, gear = float(a.gainprm[0]), float(a.gear[0])
    servo = _clip(kv * (np.asarray(u, float) - gear * np.asarray(w, float)), model, a.id)
    return _total(gear * (servo + np.asarray(f, float)), model, joint)


def drive_torque(model: mujoco.MjModel, profile: SpinProfile, t: np.ndarray, speed: np.ndarray, actuator: str,
                 joint: str, hinge_angle: np.ndarray | None = None) -> np.ndarray:
    """The motor's torque on the drum (N m) at sample times t (s, a uniform grid from 0, one sample per
    step) of a run of `model` through `profile`, with the drum's hinge speed `speed` (rad/s) and angle
    `hinge_angle` (rad; needed where the model has a PI drive's integral actuator) there."""
    t = np.asarray(t, float)
    w = np.asarray(speed, float)
    dt = float(t[1] - t[0]) if t.size > 1 else float(model.opt.timestep)
    u = spin_control(model, profile, t + 0.5 * dt, actuator, joint)
    f = np.zeros_like(w)
    if integral_actuator(model) is not None:
        if hinge_angle is None:
            raise ValueError("a PI drive's torque needs the drum hinge's angle")
        # its activation: the integral of its command held over each step, from 0 at t = 0 (the settle
        # of a cabinet on feet holds the command at 0)
        act = np.concatenate(([0.0], np.cumsum(integral_command(model, profile.omega(t[:-1] + 0.5 * dt), actuator) * dt)))
        f = integral_force(model, act, hinge_angle)
    out = np.empty_like(w)
    out[0] = instant_torque(model, actuator, joint, u[0], w[0], f[0])
    out[1:] = step_torque(model, actuator, joint, u[:-1], w[:-1], w[1:], f[:-1], f[1:])
    return out
