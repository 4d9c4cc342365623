"""The drive's speed loop in a model: the spin servo's gain, the integral actuator of a PI speed
controller, and the torque limit over both, as a machine writes them (keyed as the design table
keys them).

The drive is the model's spin actuator, a velocity servo on the drum hinge: its drum torque is
g kv (u - g w) (g its gear, w the hinge's speed, u its command, twin.sim.rollout.spin_control). A
machine's speed_kp_Nms sets its proportional gain kv g^2 (0: the model's own kv). A machine's
speed_ki_Nm > 0 adds the integral term as MuJoCo's own integrated-velocity actuator on the same
hinge, with the same gear (names.SPIN_INTEGRAL; <intvelocity>: dyntype integrator, its activation
a the integral of its command, force kp (a - g theta)): its command is the speed command g w_cmd
(no feed-forward), so a integrates to g theta_cmd and the term is Ki (theta_cmd - theta) = Ki times
the integral of the speed error, Ki = kp g^2. Both run inside MuJoCo's step (no Python per step),
integrated by the model's integrator; the feed-forward of the servo's command stays right (at the
commanded speed the integral term is zero and the servo supplies the inertia's torque, as before).

A torque limit (motor_torque_limit_Nm) bounds the spin servo's force as before (its forcerange)
and, with the integral term, the sum of the two on the hinge (the joint's actuatorfrcrange, clamped
after the transmission) and the integral term alone (its own forcerange). That last clamp is the
anti-windup MuJoCo can give inside its step: the integrator's state (theta_cmd - theta) keeps
growing while the limit binds, but the torque it asks for never exceeds the motor's; once the drum
catches up the state unwinds through an overshoot of the speed (docs/unbalance.md measures it).
Conditional integration or back-calculation would need the integrator's input to see the clamp,
which MuJoCo's integrated-velocity actuator does not.

Where the machine sets no limit the spin servo, the integral actuator and the hinge keep what the
XML draws (as the spin servo's forcerange always has). A model's XML may hold twin's integral
actuator (an exported PI machine): it is read back as the machine's speed_ki_Nm; the drum hinge's
actuatorfrcrange is twin's to write, refused by name in a model without it.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from twin.core import names
from twin.core.errors import ModelError

LIMIT_SOURCE = "machine.motor_torque_limit_Nm"


@dataclasses.dataclass(frozen=True)
class DrawnLoop:
    """What a model's XML draws of the drive: the spin servo's gainprm[0] and biasprm[2], its gear;
    whether it has twin's integral actuator, with that actuator's gainprm[0], forcelimited and
    forcerange; the drum hinge's actuatorfrclimited and actuatorfrcrange."""

    kv: float
    kv_bias: float
    gear: float
    integral: bool
    ki: float = 0.0
    integral_range: tuple[bool, float, float] = (False, 0.0, 0.0)
    hinge_range: tuple[bool, float, float] = (False, 0.0, 0.0)


def drawn(model: mujoco.MjModel, spin_actuator: str, drum_joint: str, where: str) -> DrawnLoop:
    """The drive as a compiled model of the XML draws it; ModelError for an integral actuator that is
    not twin's (an integrated velocity on the drum hinge with the spin servo's gear) or a drum hinge
    whose actuators' sum the XML clamps without it."""
    a = model.actuator(spin_actuator)
    j = model.joint(drum_joint).id
    gear = float(a.gear[0])
    hinge = (bool(model.jnt_actfrclimited[j]), *(float(v) for v in model.jnt_actfrcrange[j]))
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, names.SPIN_INTEGRAL)
    if i < 0:
        if hinge[0]:
            raise ModelError(f"{where}: the drum joint {drum_joint!r} clamps its actuators' torque "
                             f"(actuatorfrcrange {hinge[1]:g} {hinge[2]:g}); twin writes the drive's torque limit "
                             "itself (the machine's motor_torque_limit_Nm, on the spin actuator's forcerange): "
                             "remove actuatorfrcrange and give the machine the limit")
        return DrawnLoop(float(a.gainprm[0]), float(a.biasprm[2]), gear, False, hinge_range=hinge)
    b = model.actuator(i)
    ok = (int(b.trntype[0]) == int(mujoco.mjtTrn.mjTRN_JOINT) and int(b.trnid[0]) == j
          and int(b.dyntype[0]) == int(mujoco.mjtDyn.mjDYN_INTEGRATOR) and float(b.dynprm[0]) == 1.0
          and int(b.gaintype[0]) == int(mujoco.mjtGain.mjGAIN_FIXED)
          and int(b.biastype[0]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
          and float(b.gainprm[0]) >= 0 and float(b.biasprm[1]) == -float(b.gainprm[0])
          and float(b.biasprm[0]) == 0 and float(b.biasprm[2]) == 0 and float(b.gear[0]) == gear
          and not b.actlimited[0] and not b.ctrllimited[0])
    if not ok:
        raise ModelError(f"{where}: actuator {names.SPIN_INTEGRAL!r} is the name of twin's integral term of the "
                         f"drive's speed loop: an <intvelocity kp> on the drum joint {drum_joint!r} with the spin "
                         f"actuator's gear ({gear:g}), no ctrlrange, no actrange; rename this actuator")
    return DrawnLoop(float(a.gainprm[0]), float(a.biasprm[2]), gear, True, float(b.gainprm[0]),
                     (bool(b.forcelimited[0]), *(float(v) for v in b.forcerange)), hinge)


def add_integral(spec: mujoco.MjSpec, drum_joint: str, gear: float) -> None:
    """twin's integral actuator on the drum hinge (unless the spec holds it): an integrated-velocity
    servo with the spin servo's gear, its gain 0 until a machine writes it."""
    if spec.actuator(names.SPIN_INTEGRAL) is not None:
        return
    a = spec.add_actuator(name=names.SPIN_INTEGRAL, target=drum_joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    a.set_to_intvelocity(kp=0.0)
    a.gear = [gear, 0, 0, 0, 0, 0]


def writes(d: DrawnLoop, spin: str, drum: str, kp_Nms, ki_Nm, limit_Nm, integral: bool) -> dict[tuple, tuple]:
    """Each design-table key the drive's loop writes -> (value, its machine sources), for one machine
    (floats) or a batch (arrays of n: each value then (n,) or (n, 2)). integral: the layout has the
    integral actuator (the XML's, or the machine's speed_ki_Nm > 0). The spin servo's forcerange is
    the writer's (twin.model.writer), as before."""
    g = d.gear
    kp_Nms, ki_Nm, limit_Nm = (np.asarray(x, float) for x in (kp_Nms, ki_Nm, limit_Nm))
    batch = kp_Nms.ndim > 0
    own = kp_Nms == 0
    kv = np.where(own, d.kv, kp_Nms / (g * g))
    kv_bias = np.where(own, d.kv_bias, -kv)
    out = {("actuator", spin, "gainprm0"): (kv, ("machine.speed_kp_Nms",)),
           ("actuator", spin, "biasprm2"): (kv_bias, ("machine.speed_kp_Nms",))}
    if integral:
        ki = ki_Nm / (g * g)
        limited = np.isfinite(limit_Nm)
        per = np.where(limited, limit_Nm / abs(g), 0.0)

        def ranged(xml: tuple[bool, float, float], half) -> tuple:
            on = np.where(limited, True, xml[0])
            lo, hi = np.where(limited, -half, xml[1]), np.where(limited, half, xml[2])
            return on, (np.stack([lo, hi], axis=-1) if batch else [float(lo), float(hi)])

        on_i, range_i = ranged(d.integral_range, per)
        on_h, range_h = ranged(d.hinge_range, np.where(limited, limit_Nm, 0.0))
        a = names.SPIN_INTEGRAL
        out |= {("actuator", a, "gainprm0"): (ki, ("machine.speed_ki_Nm",)),
                ("actuator", a, "biasprm1"): (-ki, ("machine.speed_ki_Nm",)),
                ("actuator", a, "forcelimited"): (on_i, (LIMIT_SOURCE,)),
                ("actuator", a, "forcerange"): (range_i, (LIMIT_SOURCE,)),
                ("joint", drum, "actfrclimited"): (on_h, (LIMIT_SOURCE,)),
                ("joint", drum, "actfrcrange"): (range_h, (LIMIT_SOURCE,))}
    if not batch:
        out = {k: ((bool(v) if v.dtype == bool else float(v)) if isinstance(v, np.ndarray) and v.ndim == 0 else v, s)
               for k, (v, s) in out.items()}
    return out
