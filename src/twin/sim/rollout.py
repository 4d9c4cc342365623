"""Rolling compiled models out: the spin servo's command, one mujoco.rollout over many models on
many threads (after a settle for a cabinet on feet), and the models of designs compiled one each."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from twin.sim import control as control_mod
from twin.core import names
from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.profiles import SpinProfile
from twin.model.twin_model import TwinModel
from twin.sim.options import SimOptions, options_into

SETTLE_S = 1.0  # a cabinet on feet rests this long (drum still) before t = 0


def spin_control(model: mujoco.MjModel, profile: SpinProfile, t_mid: np.ndarray,
                 actuator: str = names.SPIN_ACTUATOR, joint: str = names.DRUM_JOINT) -> np.ndarray:
    """Velocity-servo command with inertia feed-forward, so the drum follows the profile closely.

    A velocity actuator of gear g gives the drum a torque g kv (u - g w); with
    u = g w_cmd + I w_cmd' / (g kv) the servo supplies the torque the drum's spin inertia I needs
    and only corrects the small remainder.
    """
    return servo_command(model, profile.omega(t_mid), profile.domega(t_mid), actuator, joint)


@dataclasses.dataclass(frozen=True)
class Servo:
    """The spin servo of a compiled model: velocity gain kv, gear g and the drum's spin inertia I (kg m^2)."""

    kv: float
    gear: float
    inertia: float

    @classmethod
    def of(cls, model: mujoco.MjModel, actuator: str = names.SPIN_ACTUATOR, joint: str = names.DRUM_JOINT) -> "Servo":
        a = model.actuator(actuator)
        kv, gear = float(a.gainprm[0]), float(a.gear[0])
        if kv <= 0 or not np.isclose(a.biasprm[2], -kv):
            raise InputError(f"actuator {actuator!r} must be a velocity servo (kv > 0)")
        return cls(kv, gear, float(model.dof_M0[model.jnt_dofadr[model.joint(joint).id]]))

    def command(self, omega, domega):
        """The command for a drum speed omega (rad/s) and its rate domega (rad/s^2, the inertia
        feed-forward; spin_control explains it): u = g omega + I domega / (g kv)."""
        return self.gear * omega + self.inertia * domega / (self.gear * self.kv)


def servo_command(model: mujoco.MjModel, omega, domega, actuator: str = names.SPIN_ACTUATOR,
                  joint: str = names.DRUM_JOINT):
    """The spin servo's command for a drum speed omega (rad/s) and its rate domega (rad/s^2): Servo.command."""
    return Servo.of(model, actuator, joint).command(omega, domega)


def integral_actuator(model: mujoco.MjModel) -> int | None:
    """The id of a PI drive's integral actuator in a compiled model (twin.model.drive_loop), else None."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, names.SPIN_INTEGRAL)
    return None if i < 0 else i


def integral_command(model: mujoco.MjModel, omega, actuator: str = names.SPIN_ACTUATOR):
    """A PI drive's integral actuator's command for a drum speed omega (rad/s): g omega, so that its
    activation integrates to g times the commanded angle (no feed-forward: at the commanded speed the
    integral term is zero and the servo supplies the inertia's torque)."""
    return float(model.actuator(actuator).gear[0]) * np.asarray(omega, float)


def drive_controls(model: mujoco.MjModel, profile: SpinProfile, t_mid: np.ndarray,
                   actuator: str = names.SPIN_ACTUATOR, joint: str = names.DRUM_JOINT) -> dict[int, np.ndarray]:
    """The drive's commands over the steps whose midpoints are t_mid, by actuator id: the spin servo's
    (spin_control) and, where the model has a PI drive's integral actuator, its (integral_command)."""
    out = {model.actuator(actuator).id: spin_control(model, profile, t_mid, actuator, joint)}
    i = integral_actuator(model)
    if i is not None:
        out[i] = integral_command(model, profile.omega(t_mid), actuator)
    return out



def build_models(twin: TwinModel, designs: Sequence[Design], machines: Sequence[Machine],
                 options: SimOptions) -> list[mujoco.MjModel]:
    models = []
    for d, m in zip(designs, machines):
        mm = twin.compile(d, m, gravity=options.gravity, timestep_s=options.timestep_s,
                          integrator=options.integrator)
        options_into(mm)
        models.append(mm)
    return models



def rollout_designs(models, profiles: Sequence[SpinProfile], options: SimOptions, nstep: int, contract,
                    settle: bool, poses):
    """Each model (one design each) from its rest pose through its own profile: rollout's result."""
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
    control = np.zeros((len(models), nstep, m0.nu))
    for i, m in enumerate(models):
        for a, u in drive_controls(m, profiles[i], t_mid, contract.spin_actuator, contract.drum_joint).items():
            control[i, :, a] = u
        for name, u in control_mod.commands(m, contract.control, profiles[i], nstep, dt).items():
            control[i, :, m.actuator(name).id] = u
    return rollout(models, state0, control, options.threads(), settle)


def rollout(models, state0: np.ndarray, control: np.ndarray, nthread: int, settle: bool, out=(None, None)):
    """One mujoco.rollout over the models on nthread threads (after a settle with the drum still,
    if asked); (state, sensordata, MuJoCo's warnings). out: arrays to write state and sensordata
    into (None: new ones)."""
    m0 = models[0]
    dt = float(m0.opt.timestep)
    datas = [mujoco.MjData(m0) for _ in range(min(nthread, len(models)))]
    warnings: list[str] = []
    mujoco.set_mju_user_warning(warnings.append)
    try:
        with mj_rollout.Rollout(nthread=len(datas) if len(datas) > 1 else 0) as r:
            if settle:  # let the feet find the floor with the drum still, then start the clock
                nsettle = int(round(SETTLE_S / dt))
                settled, _ = r.rollout(models, datas, state0, np.zeros((len(models), nsettle, m0.nu)))
                state0 = settled[:, -1].copy()
                state0[:, 0] = 0.0  # time
            state, sens = r.rollout(models, datas, state0, control, state=out[0], sensordata=out[1])
    finally:
        mujoco.set_mju_user_warning(None)
    return state, sens, warnings

