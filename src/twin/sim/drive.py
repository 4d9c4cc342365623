"""The drive's torque on the drum: what the spin actuator applies, as a drive measures it.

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
Sample 0 has no step before it: its force at that instant.
"""

from __future__ import annotations

import mujoco
import numpy as np

from twin.core.profiles import SpinProfile
from twin.sim.rollout import spin_control

IMPLICIT = (int(mujoco.mjtIntegrator.mjINT_IMPLICIT), int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST))


def step_factor(integrator: int, z: float) -> float:
    """R: how the integrator carries a linear decay w' = (z / dt) w over one step."""
    if int(integrator) == int(mujoco.mjtIntegrator.mjINT_RK4):
        return 1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24
    if int(integrator) in IMPLICIT:
        return 1 / (1 - z)
    return 1 + z


def drive_torque(model: mujoco.MjModel, profile: SpinProfile, t: np.ndarray, speed: np.ndarray, actuator: str,
                 joint: str) -> np.ndarray:
    """The motor's torque on the drum (N m) at sample times t (s, a uniform grid from 0, one sample per
    step) of a run of `model` through `profile`, with the drum's hinge speed `speed` (rad/s) there."""
    t = np.asarray(t, float)
    w = np.asarray(speed, float)
    dt = float(t[1] - t[0]) if t.size > 1 else float(model.opt.timestep)
    a = model.actuator(actuator)
    kv, gear = float(a.gainprm[0]), float(a.gear[0])
    u = spin_control(model, profile, t + 0.5 * dt, actuator, joint)
    dof = model.jnt_dofadr[model.joint(joint).id]
    rate = kv * gear * gear * float(model.dof_invweight0[dof]) * dt
    factor = step_factor(model.opt.integrator, -rate)
    w_inf = (w[1:] - factor * w[:-1]) / (1 - factor)
    w_eff = w_inf + (w[:-1] - w[1:]) / rate
    force = np.empty_like(w)
    force[0] = kv * (u[0] - gear * w[0])
    force[1:] = kv * (u[:-1] - gear * w_eff)
    if a.forcelimited[0]:
        force = np.clip(force, a.forcerange[0], a.forcerange[1])
    return gear * force
