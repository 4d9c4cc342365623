"""The drive's torque on the drum: what the spin actuator applies, as a drive measures it.

The spin actuator is a velocity servo on the drum hinge (twin.sim.rollout.spin_control gives its
command u, held over each step); MuJoCo applies the force kv (u - g w) (g the gear, w the hinge's
speed), clipped to the actuator's forcerange where it has one, and the drum feels that force times
g. Within a step the force falls as the drum speeds up under the held command (by kv w' dt, as much
as the inertia's own torque on a ramp at the shipped models' 5 ms step), so its value at an instant
is not what the drum got. The torque of sample k is the force's mean over the step that ends there
(the trapezoid of its values at the step's two ends, under that step's command): what a drive that
averages its current over each sample period reads, and what the drum's momentum shows (the
inertia's share of it is J w', J the drum's spin inertia, tests/test_unbalance.py checks it against
an independent solution). The trapezoid takes the drum's speed as straight within the step; the servo
bends it with its time constant J / (kv g^2), so the error grows as (kv g^2 dt / J)^2: on washer2d's
ramp to 150 rpm it is 28 % of J w' at its 5 ms step, 4.7 % at 2.5 ms, 0.7 % at 1 ms, 0.17 % at
0.5 ms (on the plateau 0.25 % of the unbalance's ripple at 5 ms, 0.005 % at 1 ms).
twin.measurement.drive simulates drive records at a step that resolves the servo (SERVO_STEP).
Sample 0 has no step before it: its force at that instant.
"""

from __future__ import annotations

import mujoco
import numpy as np

from twin.core.profiles import SpinProfile
from twin.sim.rollout import spin_control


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
    force = np.empty_like(w)
    force[0] = kv * (u[0] - gear * w[0])
    force[1:] = kv * (u[:-1] - gear * 0.5 * (w[:-1] + w[1:]))
    if a.forcelimited[0]:
        force = np.clip(force, a.forcerange[0], a.forcerange[1])
    return gear * force
