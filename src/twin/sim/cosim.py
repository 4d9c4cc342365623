"""One washer stepped from outside, a communication step at a time: the twin as a co-simulation slave
(the engine of the FMU, twin.studies.fmu), so that a controller in another tool can drive it.

The input is what a drive is given: the drum's speed command w (rad/s), through the model's own spin
servo, with the inertia feed-forward of its rate dw (rad/s^2, 0 when the master has none): the
command twin.sim.rollout.servo_command gives it, u = g w + I dw / (g kv). A model with controlled
dampers also takes their command (0 off, 1 on; every controlled damper gets it, as twin's own laws
give them one). The inputs hold over a communication step (zero-order hold), and the step runs as
whole MuJoCo steps of the model's timestep (mj_step's nstep: no Python per MuJoCo step).

The outputs at a communication point are the state there, each defined as twin's trajectories and
metrics define it (twin.sim.trajectories, twin.sim.forces, twin.core.metrics, twin.core.criteria),
computed by the same functions from the same sensors: a run driven with the commands twin gives the
rollout (the profile's speed and rate at each step's midpoint, twin.sim.rollout.spin_control) gives
`twin simulate`'s trajectory. The motor torque is twin's one definition of it (twin.sim.drive, a
trajectory's drive_torque): the drive's mean torque over the timestep that ended at the communication
point, as a drive that averages its current over its sample period reads it (at t = 0, with no step
before it, the torque at that instant with the command held). A machine with a PI speed loop
(speed_ki_Nm > 0, twin.model.drive_loop) runs it: its integral actuator takes the speed command.

A run that blows up (MuJoCo resets it, its state is not finite, the tub leaves the cabinet, the drum
runs away) raises DivergedError and stays refused; a drum faster than the step's validated envelope
(twin.sim.checks) is noted once, since the half-step check `twin simulate` would make cannot be made
here.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from twin.core import criteria, names
from twin.core.design import Design
from twin.core.errors import DivergedError, InputError
from twin.core.machine import Machine
from twin.core.metrics import rotation_vectors, stepping_margin, tub_in_cabinet, yaw_angles
from twin.core.profiles import SpinProfile
from twin.core.units import RPM
from twin.model.twin_model import INTEGRATORS, TwinModel
from twin.sim import forces
from twin.sim.checks import (DIVERGED_EXCURSION_M, DIVERGED_SPIN_ERROR, ENVELOPE, check_friction_settings,
                             in_envelope)
from twin.sim.options import SimOptions, has_friction, options_into
from twin.sim.drive import instant_torque, integral_force, step_torque
from twin.sim.rollout import SETTLE_S, Servo, integral_actuator, integral_command
from twin.sim.trajectories import cabinet_loads, extra_series, tub_travel

STEP_REL_TOL = 1e-6  # a communication step within this share of a timestep of a whole number of them is one


@dataclasses.dataclass(frozen=True)
class Signal:
    """One input or output: its name (the FMU variable's), unit and what it is."""

    name: str
    unit: str
    description: str


SPEED_COMMAND = Signal("drum_speed_command", "rad/s", "the drum's speed command, through the model's spin servo")
ACCELERATION_COMMAND = Signal("drum_acceleration_command", "rad/s2",
                              "the speed command's rate: the servo's inertia feed-forward (0: none, the servo lags "
                              "a changing command a little more)")
DAMPER_COMMAND = Signal("damper_command", "1", "the controlled dampers' command, 0 (off) to 1 (on), all of them")

# The drive's signals carry _true: the drum speed and torque themselves, beside which a drive's own
# measurement of them (sampled, quantised) can sit.
DRIVE = (Signal("drum_speed_true", "rad/s", "the drum's speed on its hinge, relative to the tub (twin's spin)"),
         Signal("motor_torque_true", "N.m", "the drive's torque on the drum: its mean over the timestep that ended here "
                                           "(twin's drive_torque; at t = 0 the torque at that instant)"),
         Signal("drum_angle", "rad", "the drum's angle, from the unbalance's angle in the drawing (twin's angle)"))
TUB = (Signal("tub_x", "m", "the tub centre's horizontal travel from its rest pose, in the cabinet (twin's x)"),
       Signal("tub_z", "m", "the tub centre's vertical travel from its rest pose, in the cabinet (twin's z)"))
TUB_3D = (Signal("tub_y", "m", "the tub centre's travel along the drum axis from its rest pose, in the cabinet"),
          Signal("tub_rock_x", "rad", "the tub's rotation about x from rest, in the cabinet (twin's rock_x)"),
          Signal("tub_roll_y", "rad", "the tub's rotation about the drum axis y from rest, in the cabinet (roll_y)"),
          Signal("tub_yaw_z", "rad", "the tub's rotation about the vertical from rest, in the cabinet (yaw_z)"))
CABINET = (Signal("f_hor", "N", "the dynamic horizontal force of the suspension on the cabinet, +x (twin's f_hor)"),
           Signal("f_ver", "N", "the dynamic vertical force of the suspension on the cabinet, positive downward "
                                "(twin's f_ver)"),
           Signal("stepping_margin", "N", "(f_ver + M g) fc - |f_hor| now: > 0 while friction holds the cabinet "
                                          "(the paper's stepping criterion)"),
           Signal("stepping_margin_min", "N", "the least stepping margin so far: twin's stepping_margin_N of the run"))
CABINET_3D = (Signal("f_y", "N", "the dynamic force of the suspension on the cabinet along the drum axis, world y"),)
FEET = (Signal("translational_margin", "N", "the 3D translational stepping criterion now (twin.core.criteria)"),
        Signal("rotational_margin", "N.m", "the 3D rotational stepping criterion now (twin.core.criteria)"),
        Signal("lift_margin", "N", "the least foot's normal force now, of a cabinet held on its feet (twin.core.criteria)"))
FREE_CABINET = (Signal("cabinet_slide", "m", "how far the cabinet has slid on the floor from its start (horizontal)"),
                Signal("cabinet_yaw", "rad", "how far the cabinet has turned about the vertical from its start"),
                Signal("foot_lift", "m", "the highest any foot has risen from its start now"))


def profile_commands(profile: SpinProfile, t_s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """A spin profile as this slave's inputs at communication points t_s (s) of one timestep dt each: the
    speed command and its rate that twin's rollout holds over the step starting at each (the profile at the
    step's midpoint, twin.sim.rollout.spin_control), so that the run is `twin simulate`'s."""
    t_mid = np.asarray(t_s, float) + dt / 2
    return profile.omega(t_mid), profile.domega(t_mid)


def inputs_of(twin: TwinModel) -> tuple[Signal, ...]:
    """The inputs a model takes: the speed command and its rate; the damper command where it has controlled dampers."""
    return (SPEED_COMMAND, ACCELERATION_COMMAND) + ((DAMPER_COMMAND,) if twin.contract.control is not None else ())


def outputs_of(twin: TwinModel) -> tuple[Signal, ...]:
    """The outputs a model gives: the drive, the tub and the cabinet; the 3D ones on 3D models, the feet's
    criteria where it has feet, what the cabinet did where it stands free on them."""
    c = twin.contract
    out = DRIVE + TUB + (TUB_3D if c.tub_rotates else ()) + CABINET + (CABINET_3D if c.tub_rotates else ())
    return out + (FEET if c.feet else ()) + (FREE_CABINET if c.cabinet_free else ())


def validated_top_speed(twin: TwinModel, model: mujoco.MjModel) -> tuple[float, str]:
    """The fastest drum speed (rad/s) at which the model's step lies inside the validated envelope
    (twin.sim.checks: inf for a friction model inside its own, 0 where no speed is), and why not faster."""
    inside, why = in_envelope(model, SpinProfile(rpm=0.0), twin)
    if not inside:
        return 0.0, why
    if has_friction(model):
        return math.inf, ""
    name = next(n for n, v in INTEGRATORS.items() if int(v) == int(model.opt.integrator))
    dt = float(model.opt.timestep)
    return ENVELOPE[name]["spin"] / dt, f"spin number (top speed x dt) {ENVELOPE[name]['spin']:g} at dt = {dt:g} s"


class CoSim:
    """A washer (design, machine and run options) at its rest pose, stepped by step(); outputs() reads it."""

    def __init__(self, twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
                 options: SimOptions | None = None):
        options = options or SimOptions()
        self.twin, self.options = twin, options
        self.design = twin.check_design(twin.design if design is None else design)
        self.machine = machine or twin.machine
        model = twin.compile(self.design, self.machine, gravity=options.gravity, timestep_s=options.timestep_s,
                             integrator=options.integrator)
        options_into(model)
        check_friction_settings(twin, model, options)
        c = twin.contract
        self.model, self.dt = model, float(model.opt.timestep)
        self.data = data = mujoco.MjData(model)
        pose = twin.rest_pose(model)
        if pose is not None:
            data.qpos[:] = pose
        self.spin_id = model.actuator(c.spin_actuator).id
        self.servo = Servo.of(model, c.spin_actuator, c.drum_joint)  # refuses a spin actuator that is no servo
        self.integral_id = integral_actuator(model)  # a PI drive's integral actuator, else None
        drum = model.joint(c.drum_joint).id
        self.drum_qpos, self.drum_dof = int(model.jnt_qposadr[drum]), int(model.jnt_dofadr[drum])
        self._last_step: tuple | None = None  # (command, speed, integral force) at the last timestep's start
        self.damper_ids = [model.actuator(a).id for a in c.control.actuators] if c.control is not None else []
        self.get = _Slices(model)
        self.inputs, self.outputs_list = inputs_of(twin), outputs_of(twin)
        self.top_validated, self.envelope_why = validated_top_speed(twin, model)
        self.notes: list[str] = []  # what the master should be told (drained by the FMU's log)
        self._warned_envelope = False
        self.speed_command = self.acceleration_command = self.damper_command = 0.0
        self._top_command = 0.0
        self.failed: str | None = None
        self.steps_done = 0  # timesteps since t = 0 (MuJoCo's own clock restarts where it resets a run)
        if c.cabinet_free:  # as twin's rollout: the feet find the floor with the drum still, then the clock starts
            self._steps(int(round(SETTLE_S / self.dt)))
            state = self._state()
            mujoco.mj_resetData(model, data)
            mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
            data.time = 0.0
        self._forward()
        self._warnings = self._warning_count()
        self._start = self._series()
        self._extra = tuple(self._start["extra"])  # the series extra_series reads of this model
        self._margin_min = math.inf
        self._values: dict[str, float] | None = None
        self.outputs()

    # -- stepping ------------------------------------------------------------------------------------
    def set_inputs(self, speed: float | None = None, acceleration: float | None = None,
                   damper: float | None = None) -> None:
        """Set the inputs that are given (InputError for a value that is not a finite number, or a damper
        command outside [0, 1]); they hold until set again."""
        for signal, value in ((SPEED_COMMAND, speed), (ACCELERATION_COMMAND, acceleration), (DAMPER_COMMAND, damper)):
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"input {signal.name} must be a finite number ({signal.unit}), got {value!r}")
            if signal is DAMPER_COMMAND and not (self.damper_ids and 0.0 <= value <= 1.0):
                raise InputError(f"input {signal.name} must lie in [0, 1], got {value!r}" if self.damper_ids else
                                 f"input {signal.name}: {self.twin.where} has no controlled dampers")
        self.speed_command = float(speed) if speed is not None else self.speed_command
        self.acceleration_command = float(acceleration) if acceleration is not None else self.acceleration_command
        self.damper_command = float(damper) if damper is not None else self.damper_command

    def steps_of(self, step_s: float) -> int:
        """The whole number of timesteps a communication step is (InputError naming it otherwise)."""
        n = round(step_s / self.dt) if math.isfinite(step_s) and step_s > 0 else 0
        if n < 1 or abs(step_s - n * self.dt) > STEP_REL_TOL * self.dt:
            raise InputError(f"communication step {step_s!r} s is not a whole multiple of the model's timestep "
                             f"{self.dt:g} s (give it as n x {self.dt:g} s)")
        return n

    def step(self, step_s: float) -> None:
        """Advance a communication step of step_s seconds (a whole number of timesteps), the inputs held."""
        if self.failed:
            raise DivergedError(f"the run diverged earlier ({self.failed}); start a new one")
        n = self.steps_of(step_s)
        self._control()
        self._top_command = max(self._top_command, abs(self.speed_command))
        if n > 1:
            self._steps(n - 1)
        self._last_step = (float(self.data.ctrl[self.spin_id]), self._hinge_speed(), self._integral_force())
        self._steps(1)
        self.steps_done += n
        self._forward()
        self._check(self._series())
        self._values = self._point()

    @property
    def time(self) -> float:
        """The time of the current communication point (s, from 0)."""
        return self.steps_done * self.dt

    def _control(self) -> None:
        self.data.ctrl[self.spin_id] = self.servo.command(self.speed_command, self.acceleration_command)
        if self.integral_id is not None:
            self.data.ctrl[self.integral_id] = integral_command(self.model, self.speed_command,
                                                                self.twin.contract.spin_actuator)
        for i in self.damper_ids:
            self.data.ctrl[i] = self.damper_command

    def _command(self) -> tuple[float, float, float]:
        return self.speed_command, self.acceleration_command, self.damper_command

    def _forward(self) -> None:
        """mj_forward with the command now held: the state's accelerations, forces and sensors."""
        self._control()
        mujoco.mj_forward(self.model, self.data)
        self._forwarded = self._command()

    def _steps(self, n: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)

    def _hinge_speed(self) -> float:
        return float(self.data.qvel[self.drum_dof])

    def _integral_force(self) -> float:
        """The PI drive's integral actuator's force at this state (0 without one; twin.sim.drive)."""
        if self.integral_id is None:
            return 0.0
        act = self.data.act[self.model.actuator_actadr[self.integral_id]]
        return float(integral_force(self.model, act, self.data.qpos[self.drum_qpos]))

    def motor_torque(self) -> float:
        """The drive's torque on the drum (N m): its mean over the last timestep (twin.sim.drive.step_torque,
        as a trajectory's drive_torque), at t = 0 the torque at that instant with the command held."""
        c = self.twin.contract
        if self._last_step is None:
            return float(instant_torque(self.model, c.spin_actuator, c.drum_joint, self.data.ctrl[self.spin_id],
                                        self._hinge_speed(), self._integral_force()))
        u, w0, f0 = self._last_step
        return float(step_torque(self.model, c.spin_actuator, c.drum_joint, u, w0, self._hinge_speed(), f0,
                                 self._integral_force()))

    def _state(self) -> np.ndarray:
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        out = np.empty(mujoco.mj_stateSize(self.model, full))
        mujoco.mj_getState(self.model, self.data, out, full)
        return out

    def _warning_count(self) -> int:
        w = mujoco.mjtWarning
        return sum(int(self.data.warning[k].number) for k in (w.mjWARN_BADQACC, w.mjWARN_BADQPOS, w.mjWARN_BADQVEL))

    def _check(self, s: dict) -> None:
        """DivergedError for a run that blew up (twin.sim.trajectories' bounds); a note past the envelope."""
        d, t = self.data, self.time
        why = None
        if self._warning_count() > self._warnings:
            why = "MuJoCo reset an unstable simulation"
        elif not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            why = "non-finite state"
        elif np.max(np.abs(s["travel"] - self._start["travel"])) > DIVERGED_EXCURSION_M:
            why = f"tub excursion above {DIVERGED_EXCURSION_M} m"
        elif abs(s["spin"]) > (1 + DIVERGED_SPIN_ERROR) * self._top_command + 10.0:
            why = "drum speed left its command (integrator unstable)"
        if why:
            self.failed = f"{why} by t = {t:.4g} s"
            raise DivergedError(f"the run diverged: {self.failed}")
        fastest = max(abs(s["spin"]), abs(self.speed_command))
        if fastest > self.top_validated and not self._warned_envelope:
            self._warned_envelope = True
            self.notes.append(
                f"at t = {t:.4g} s the drum ({fastest / RPM:.0f} rpm) is past the step's validated envelope "
                + (f"({self.envelope_why})" if self.top_validated == 0 else
                   f"({self.top_validated / RPM:.0f} rpm: {self.envelope_why})")
                + ": twin simulate would check such a run at half the step; build the FMU with a smaller --dt")

    # -- outputs -------------------------------------------------------------------------------------
    def _series(self) -> dict[str, np.ndarray]:
        """The sensor-borne quantities at this state, as one-sample series of twin's functions."""
        sens = self.data.sensordata.copy()[None, None, :]
        get = self.get
        extra = {k: get(sens, k) for k in self._extra} if hasattr(self, "_extra") else extra_series(get, sens, self.model)
        out = {"sens": sens, "extra": extra, "travel": tub_travel(get(sens, names.SENSOR_TUB_POS), extra)[0, 0],
               "spin": float(get(sens, names.SENSOR_DRUM_SPEED)[0, 0])}
        if names.SENSOR_TUB_QUAT in extra:
            out["tub_quat"] = tub_in_cabinet(extra[names.SENSOR_TUB_QUAT], extra.get(names.SENSOR_CABINET_QUAT))[0, 0]
        return out

    def outputs(self) -> dict[str, float]:
        """Every output (outputs_of) at the current communication point, by name (SI units)."""
        if self._command() != self._forwarded:  # a new command moves the torque and its reaction on the cabinet
            self._forward()
            self._values = None
        if self._values is None:
            self._values = self._point()
        return self._values

    def _margin(self, s: dict) -> tuple[float, np.ndarray]:
        """The paper's stepping margin now (N), and the dynamic force on the cabinet (world, N)."""
        force = forces.cabinet_force([self.model], s["sens"], self.get, self.twin.contract.group_bodies)[0, 0]
        return float(stepping_margin(float(force[0]), float(-force[2]), self.machine.machine_mass_kg,
                                     self.machine.friction)), force

    def _point(self) -> dict[str, float]:
        """The outputs at this state and command (the stepping margin's least so far counts it)."""
        twin, m, c = self.twin, self.model, self.twin.contract
        s = self._series()
        sens, extra, get = s["sens"], s["extra"], self.get
        travel = s["travel"] - self._start["travel"]
        margin, force = self._margin(s)
        f_hor, f_ver = float(force[0]), float(-force[2])
        self._margin_min = min(self._margin_min, margin)
        values = {"drum_speed_true": s["spin"],
                  "motor_torque_true": self.motor_torque(),
                  "drum_angle": float(get(sens, names.SENSOR_DRUM_ANGLE)[0, 0]) + self.machine.unbalance_angle_rad,
                  "tub_x": float(travel[0]), "tub_z": float(travel[2]), "f_hor": f_hor, "f_ver": f_ver,
                  "stepping_margin": margin, "stepping_margin_min": self._margin_min}
        if c.tub_rotates:
            rv = rotation_vectors(np.stack([self._start["tub_quat"], s["tub_quat"]]))[1]
            values.update(tub_y=float(travel[1]), tub_rock_x=float(rv[0]), tub_roll_y=float(rv[1]),
                          tub_yaw_z=float(rv[2]), f_y=float(force[1]))
        if c.feet:
            loads = cabinet_loads(twin, [m], [self.machine], sens, get)
            got = criteria.margins(loads["feet_xy_m"][0, 0], loads["cabinet_load_N"][0, 0],
                                   loads["cabinet_load_Nm"][0, 0], self.machine.friction)
            values.update(translational_margin=float(got["translational_margin_N"]),
                          rotational_margin=float(got["rotational_margin_Nm"]), lift_margin=float(got["lift_margin_N"]))
        if c.cabinet_free:
            start = self._start["extra"]
            cab, cab0 = extra[names.SENSOR_CABINET_POS][0, 0], start[names.SENSOR_CABINET_POS][0, 0]
            feet = [k for k in extra if k.startswith("foot_") and k.endswith("_pos")]
            lift = (max(float(extra[k][0, 0, 2] - start[k][0, 0, 2]) for k in feet) if feet
                    else float(cab[2] - cab0[2]))
            q = np.stack([start[names.SENSOR_CABINET_QUAT][0, 0], extra[names.SENSOR_CABINET_QUAT][0, 0]])
            values.update(cabinet_slide=float(math.hypot(cab[0] - cab0[0], cab[1] - cab0[1])),
                          cabinet_yaw=float(yaw_angles(q)[1]), foot_lift=lift)
        return values


class _Slices(forces.Slices):
    """forces.Slices with each sensor's columns looked up once (a co-simulation reads them every step)."""

    def __init__(self, model: mujoco.MjModel):
        super().__init__(model)
        self._columns: dict[str, tuple[int, int]] = {}

    def __call__(self, sens: np.ndarray, name: str) -> np.ndarray:
        if name not in self._columns:
            i = self.model.sensor(name).id
            self._columns[name] = (int(self.model.sensor_adr[i]), int(self.model.sensor_dim[i]))
        adr, dim = self._columns[name]
        out = sens[..., adr:adr + dim]
        return out[..., 0] if dim == 1 else out
