"""The drive's own signals as a model: drum speed from its Hall sensors (or encoder) and motor torque
from its current sensor, read at the drive's sample rate; drive records and synthetic ones of the twin.

The drive record format (CSV with a header row): ``t`` (s), ``speed_rpm`` (the drum's speed),
``torque_Nm`` (the motor's torque on the drum), and optionally ``ax``, ``az`` (the tub
accelerometer, m/s^2, as in an accelerometer record; ``ay`` may be there too and is not used).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.profiles import SpinProfile
from twin.core.units import RPM
from twin.measurement.sensor import SensorModel, record_step

if TYPE_CHECKING:
    from twin.core.trajectory import Trajectory
    from twin.model.twin_model import TwinModel
    from twin.sim.simulation import SimOptions

COLUMNS = ("t", "speed_rpm", "torque_Nm")
ACC_COLUMNS = ("ax", "az")


@dataclasses.dataclass(frozen=True)
class DriveSensor:
    """The drive's speed and torque measurement (a washing machine's motor drive, logged).

    Speed: the drive counts counts_per_rev edges per drum turn (Hall sensors of a direct drive: 24
    pole pairs x 6 edges = 144) and reads the speed edge to edge, as drives do at low speed: the
    angle between the last two edges over the time between them (or over the time since the last
    edge, when that is longer: a drum that slows), rounded to speed_resolution_rpm. It reads the
    drum turning forward only (a spin). Torque: the motor's torque on the drum as the drive computes
    it from its phase currents, quantise(clip(torque + noise)): white Gaussian noise of RMS
    torque_noise_Nm, clipped to +-torque_range_Nm and quantised to 2^torque_bits levels over the
    range (0 bits: none). Both are read at fs_hz.
    """

    fs_hz: float = 200.0
    counts_per_rev: int = 144
    speed_resolution_rpm: float = 0.1
    torque_noise_Nm: float = 0.1
    torque_range_Nm: float = 50.0
    torque_bits: int = 12
    seed: int = 0

    def __post_init__(self):
        if not (math.isfinite(self.fs_hz) and self.fs_hz > 0):
            raise InputError(f"drive sample rate must be > 0 Hz, got {self.fs_hz!r}")
        for name in ("counts_per_rev", "torque_bits"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise InputError(f"drive {name} must be an integer, got {v!r}")
        if self.counts_per_rev < 1:
            raise InputError(f"drive counts_per_rev must be >= 1, got {self.counts_per_rev!r}")
        if not 0 <= self.torque_bits <= 32:
            raise InputError(f"drive torque_bits must lie in 0..32 (0: none), got {self.torque_bits!r}")
        if not (math.isfinite(self.speed_resolution_rpm) and self.speed_resolution_rpm >= 0):
            raise InputError(f"drive speed_resolution_rpm must be >= 0, got {self.speed_resolution_rpm!r}")
        if not (math.isfinite(self.torque_noise_Nm) and self.torque_noise_Nm >= 0):
            raise InputError(f"drive torque_noise_Nm must be >= 0, got {self.torque_noise_Nm!r}")
        if not (math.isfinite(self.torque_range_Nm) and self.torque_range_Nm > 0):
            raise InputError(f"drive torque_range_Nm must be > 0, got {self.torque_range_Nm!r}")

    @property
    def torque_lsb_Nm(self) -> float:
        return 2 * self.torque_range_Nm / 2 ** self.torque_bits if self.torque_bits else 0.0

    def read_speed(self, t_sim: np.ndarray, angle: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The speed readings (rpm) at times t of a drum whose hinge angle (rad) is `angle` at t_sim
        (a finer grid, linearly interpolated between its samples for the edge times)."""
        step = 2 * math.pi / self.counts_per_rev
        turned = np.maximum.accumulate(np.asarray(angle, float) - float(angle[0]))
        levels = step * np.arange(1, int(turned[-1] // step) + 1)
        i = np.clip(np.searchsorted(turned, levels, side="left"), 1, max(1, turned.size - 1))
        a0, a1 = turned[i - 1], turned[i]
        frac = np.where(a1 > a0, (levels - a0) / np.where(a1 > a0, a1 - a0, 1.0), 1.0)
        edges = t_sim[i - 1] + frac * (t_sim[i] - t_sim[i - 1])
        j = np.searchsorted(edges, t, side="right")  # edges seen by each reading
        speed = np.zeros(t.size)
        ok = j >= 2
        last, before = edges[np.maximum(j - 1, 0)], edges[np.maximum(j - 2, 0)]
        span = np.maximum(last - before, t - last)
        speed[ok] = step / span[ok] / RPM
        q = self.speed_resolution_rpm
        return np.round(speed / q) * q if q > 0 else speed

    def read_torque(self, torque: np.ndarray) -> tuple[np.ndarray, int]:
        """Torque readings (N m) of true torques, and how many clipped."""
        out = np.asarray(torque, float).copy()
        if self.torque_noise_Nm > 0:
            out += self.torque_noise_Nm * np.random.default_rng(self.seed).standard_normal(out.shape)
        r = self.torque_range_Nm
        clipped = int(np.count_nonzero(np.abs(out) > r))
        out = np.clip(out, -r, r)
        if self.torque_bits:
            q = self.torque_lsb_Nm
            out = np.clip(np.round(out / q) * q, -r, r)
        return out, clipped

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class DriveRecord:
    """A drive record on a uniform grid: t (n,) s, speed_rpm and torque_Nm (n,), and the tub
    accelerometer's x and z (n, 2) m/s^2 where the record has it (else None)."""

    t: np.ndarray
    speed_rpm: np.ndarray
    torque_Nm: np.ndarray
    fs_hz: float
    acc_xz: np.ndarray | None = None
    source: str = "<memory>"
    checks: dict | None = None

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    def as_dict(self) -> dict:
        return {"source": self.source, "samples": int(self.t.size), "fs_hz": self.fs_hz,
                "t_start_s": float(self.t[0]), "duration_s": self.duration_s,
                "accelerometer": self.acc_xz is not None, "checks": self.checks}

    def columns(self) -> dict[str, np.ndarray]:
        out = {"t": self.t, "speed_rpm": self.speed_rpm, "torque_Nm": self.torque_Nm}
        if self.acc_xz is not None:
            out |= {"ax": self.acc_xz[:, 0], "az": self.acc_xz[:, 1]}
        return out


def drum_inertia(twin: TwinModel, design: Design, machine: Machine) -> float:
    """The drum's spin inertia with its load as the drive sees it (kg m^2): the drum hinge's entry of
    the mass matrix at rest (the drum, the unbalance at its radius, the unbalance's own inertia)."""
    model = twin.compile(design, machine)
    return float(model.dof_M0[model.jnt_dofadr[model.joint(twin.contract.drum_joint).id]])


@dataclasses.dataclass(frozen=True)
class DrumInertia:
    """drum_inertia of one design and machine for any unbalance mass and angle, from two compiles.

    The hinge's entry is affine in the unbalance's mass (the body keeps its distance from the axis and
    its own inertia) and blind to its angle (a turn about the axis): of() compiles the machine at two
    masses and at() reads each machine off the line. A measurement's correction asks for it once per
    record and run, where a compile each would cost more than the fit; the caller holds it for the
    (design, machine) it was made for, and at() refuses any other."""

    design: Design
    machine: Machine  # the machine it was made for, at MASSES_KG[0] and angle 0
    j0_kg_m2: float  # the inertia at no unbalance
    slope_m2: float  # its change per kg of unbalance (r^2 and the body's own inertia per kg)

    MASSES_KG = (0.1, 1.0)

    @classmethod
    def of(cls, twin: TwinModel, design: Design, machine: Machine) -> DrumInertia:
        a, b = cls.MASSES_KG
        ja, jb = (drum_inertia(twin, design, machine.replace(unbalance_mass_kg=m)) for m in (a, b))
        slope = (jb - ja) / (b - a)
        return cls(design, cls._rest(machine), ja - slope * a, slope)

    @classmethod
    def _rest(cls, machine: Machine) -> Machine:
        return machine.replace(unbalance_mass_kg=cls.MASSES_KG[0], unbalance_angle_rad=0.0)

    def at(self, design: Design, machine: Machine) -> float:
        """drum_inertia(twin, design, machine) for this line's design and machine at any unbalance mass
        and angle (ValueError for another: a line is one machine's)."""
        if design != self.design or self._rest(machine) != self.machine:
            raise ValueError("DrumInertia.at: the design or machine (other than its unbalance's mass and angle) is "
                             "not the one the line was made for")
        return self.j0_kg_m2 + self.slope_m2 * machine.unbalance_mass_kg


def truth_of(twin: TwinModel, design: Design, machine: Machine, inertia: DrumInertia | None = None) -> dict[str, float]:
    """What a drive record of this machine should give: the unbalance (kg m, kg, its angle at t = 0 in
    rad from +x towards +z) and the drum's spin inertia with its load (kg m^2; read off inertia, the
    machine's DrumInertia, where the caller holds one for many records)."""
    return {"unbalance_kg_m": machine.unbalance_mass_kg * machine.unbalance_radius_m,
            "unbalance_kg": machine.unbalance_mass_kg, "radius_m": machine.unbalance_radius_m,
            "unbalance_angle_rad": machine.unbalance_angle_rad,
            "inertia_kg_m2": inertia.at(design, machine) if inertia else drum_inertia(twin, design, machine)}


# A drive record is simulated at a step of at most the spin servo's time constant: at 0.72 of it its
# torque's 50 ms means lie within 0.2 % of the unbalance's ripple of a 20 times finer step's on the
# plateau (washer2d at 2.5 ms: 0.0047 N m of 2.9 N m; 0.026 N m at 5 ms, 1.44 time constants).
SERVO_STEP = 1.0


def drive_step(twin: TwinModel, options: SimOptions, fs_hz: float, design: Design | None = None,
               machine: Machine | None = None) -> tuple[SimOptions, int]:
    """options at the simulation step for a drive record at fs_hz, and the steps per reading: the
    step of record_step no longer than SERVO_STEP of the spin servo's time constant J / (kv g^2), J the
    empty drum's effective inertia (1 / the hinge's inverse-inertia entry; twin.sim.drive)."""
    design = design or twin.design
    machine = (machine or twin.machine).replace(unbalance_mass_kg=1e-3)
    model = twin.compile(design, machine)
    a = model.actuator(twin.contract.spin_actuator)
    dof = model.jnt_dofadr[model.joint(twin.contract.drum_joint).id]
    servo = 1.0 / (float(model.dof_invweight0[dof]) * float(a.gainprm[0]) * float(a.gear[0]) ** 2)
    limit = min(SERVO_STEP * servo, options.timestep(twin))
    return record_step(twin, dataclasses.replace(options, timestep_s=limit), fs_hz)


def record_of(traj: Trajectory, sensor: DriveSensor, every: int) -> tuple[DriveRecord, int]:
    """The drive record of a simulated run (sampled every `every` simulation steps), and how many
    torque readings clipped."""
    if traj.drive_torque is None:
        raise InputError("the run holds no drive torque (it ran for metrics only)")
    idx = np.arange(0, traj.t.size, every)
    t = traj.t[idx]
    hinge = traj.angle - traj.machine.unbalance_angle_rad
    speed = sensor.read_speed(traj.t, hinge, t)
    torque, clipped = sensor.read_torque(traj.drive_torque[idx])
    return DriveRecord(t=t, speed_rpm=speed, torque_Nm=torque, fs_hz=sensor.fs_hz, source="synthetic"), clipped


@dataclasses.dataclass(frozen=True)
class DriveSynthetic:
    """A synthetic drive record with its truth: the true speed (rpm) and torque (N m) at the record's
    samples, and truth_of's values."""

    record: DriveRecord
    rpm: np.ndarray
    torque_Nm: np.ndarray
    truth: dict[str, float]
    clipped: int
    trajectory: Trajectory
    samples: np.ndarray  # the trajectory's samples the record reads
    acc: np.ndarray | None = None  # the accelerometer's readings (n, 3) m/s^2, where it was read

    @property
    def ok(self) -> bool:
        return self.trajectory.ok


def synthesize_drive(twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
                     profile: SpinProfile | None = None, sensor: DriveSensor | None = None,
                     options: SimOptions | None = None, accelerometer: SensorModel | None = None) -> DriveSynthetic:
    """A synthetic drive record of the twin (with gravity on unless options say otherwise: the drive
    feels the unbalance's weight as a once-per-turn torque), simulated at a step of 1/(n fs) that
    resolves the spin servo (drive_step), so that every reading falls on a simulation sample."""
    from twin.sim.simulation import SimOptions, simulate

    sensor = sensor or DriveSensor()
    design = design or twin.design
    machine = machine or twin.machine
    profile = profile or measurement_profile()
    options = options or SimOptions(gravity=True)
    if options.gravity is None:
        options = dataclasses.replace(options, gravity=True)
    if accelerometer is not None and accelerometer.fs_hz != sensor.fs_hz:
        raise InputError(f"the accelerometer ({accelerometer.fs_hz:g} Hz) and the drive ({sensor.fs_hz:g} Hz) "
                         "must share one sample rate in one record")
    options, every = drive_step(twin, options, sensor.fs_hz, design, machine)
    traj = simulate(twin, design, machine, profile, options)[0]
    gravity = bool(np.any(twin.gravity_vector(options.gravity)))
    rec, clipped = record_of(traj, sensor, every)
    idx = np.arange(0, traj.t.size, every)
    acc = None
    if accelerometer is not None:
        acc = accelerometer.read(traj.acc[idx], gravity_in_acc=gravity)[0]
        rec = dataclasses.replace(rec, acc_xz=acc[:, [0, 2]])
    return DriveSynthetic(record=rec, rpm=traj.spin[idx] / RPM, torque_Nm=traj.drive_torque[idx],
                          truth=truth_of(twin, design, machine), clipped=clipped, trajectory=traj, samples=idx, acc=acc)


# The measurement a controller makes before the spin (the default of synthesize_drive, twin cycle):
# the drum brought to a plateau speed quickly (first-order lag tau), held there, then ramped on by
# RAMP_RPM to read the load's inertia. The laundry sticks to the drum from about 60 rpm at 0.25 m.
PLATEAU_RPM = 90.0
PLATEAU_S = 8.0
RAMP_RPM = 60.0
RAMP_S = 2.0
MEASUREMENT_TAU_S = 0.5


def measurement_profile(plateau_rpm: float = PLATEAU_RPM, plateau_s: float = PLATEAU_S, ramp_rpm: float = RAMP_RPM,
                        ramp_s: float = RAMP_S, tau_s: float = MEASUREMENT_TAU_S) -> SpinProfile:
    """The plateau-and-ramp measurement run: plateau_rpm from the start for plateau_s, then on towards
    plateau_rpm + ramp_rpm for ramp_s (both approached with the lag tau_s)."""
    return SpinProfile(kind="ramp", rpm=plateau_rpm + ramp_rpm, tau_s=tau_s, duration_s=plateau_s + ramp_s,
                       plateau_rpm=plateau_rpm, plateau_s=plateau_s)
