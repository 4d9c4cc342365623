"""A triaxial accelerometer and its DAQ as a model, and synthetic records of the twin through it."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.profiles import RPM, SpinProfile
from twin.measurement.record import Record, STANDARD_G

if TYPE_CHECKING:
    from twin.model.twin_model import TwinModel
    from twin.sim.simulation import SimOptions
    from twin.sim.simulation import Trajectory


MAX_SIM_STEP_S = 0.005  # the twin's converged default step (scripts/convergence.py)


@dataclasses.dataclass(frozen=True)
class SensorModel:
    """A triaxial accelerometer and its DAQ (the paper's rig: +-10 g, 300 Hz).

    The reading of each axis is  quantise(clip(a + g_z + bias + noise)):  a the tub's acceleration,
    g_z = +GRAVITY on az when gravity is True (the sensor feels gravity; the twin simulates without
    it by default), bias a constant per axis (m/s^2), noise white Gaussian with RMS noise_m_s2 per
    axis, clip to +-range_g, quantise to 2^bits levels over the range (bits 0: no quantisation).
    """

    fs_hz: float = 300.0
    range_g: float = 10.0
    gravity: bool = True
    bias_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_m_s2: float = 0.02
    bits: int = 16
    seed: int = 0

    def __post_init__(self):
        if not (math.isfinite(self.fs_hz) and self.fs_hz > 0):
            raise InputError(f"sample rate must be > 0 Hz, got {self.fs_hz!r}")
        if not (math.isfinite(self.range_g) and self.range_g > 0):
            raise InputError(f"sensor range must be > 0 g, got {self.range_g!r}")
        if len(self.bias_m_s2) != 3 or not all(math.isfinite(b) for b in self.bias_m_s2):
            raise InputError(f"bias must be three finite numbers (ax, ay, az), got {self.bias_m_s2!r}")
        if not (math.isfinite(self.noise_m_s2) and self.noise_m_s2 >= 0):
            raise InputError(f"noise RMS must be >= 0 m/s^2, got {self.noise_m_s2!r}")
        if isinstance(self.bits, bool) or not isinstance(self.bits, int) or not 0 <= self.bits <= 32:
            raise InputError(f"quantisation bits must be an integer in 0..32 (0: none), got {self.bits!r}")
        object.__setattr__(self, "bias_m_s2", tuple(float(b) for b in self.bias_m_s2))

    @property
    def range_m_s2(self) -> float:
        return self.range_g * STANDARD_G

    @property
    def lsb_m_s2(self) -> float:
        """Quantisation step (0 when bits is 0)."""
        return 2 * self.range_m_s2 / 2 ** self.bits if self.bits else 0.0

    def read(self, acc: np.ndarray, gravity_in_acc: bool = False) -> tuple[np.ndarray, int]:
        """Sensor readings (n, 3) in m/s^2 of true accelerations acc (n, 3), and how many clipped.

        gravity_in_acc: acc already holds gravity (a simulation run with gravity on); it is kept
        when the sensor sees gravity and taken out when it does not.
        """
        from twin.model.twin_model import GRAVITY

        acc = np.asarray(acc, float)
        out = acc + np.asarray(self.bias_m_s2)
        if self.gravity != gravity_in_acc:
            out[:, 2] += GRAVITY if self.gravity else -GRAVITY
        if self.noise_m_s2 > 0:
            out += self.noise_m_s2 * np.random.default_rng(self.seed).standard_normal(out.shape)
        r = self.range_m_s2
        clipped = int(np.count_nonzero(np.abs(out) > r))
        out = np.clip(out, -r, r)
        if self.bits:
            q = self.lsb_m_s2
            out = np.clip(np.round(out / q) * q, -r, r)
        return out, clipped

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Synthetic:
    """A synthetic record with its ground truth at the record's samples (x, z in m, rpm)."""

    record: Record
    x_m: np.ndarray
    z_m: np.ndarray
    rpm: np.ndarray
    clipped: int
    trajectory: Trajectory

    @property
    def ok(self) -> bool:
        return self.trajectory.ok


def sim_step(fs_hz: float, max_step_s: float = MAX_SIM_STEP_S) -> tuple[float, int]:
    """The simulation step for a record at fs_hz: 1 / (n fs) with the smallest n that keeps it
    at or below max_step_s, so every record sample is a simulation sample (no interpolation)."""
    n = max(1, math.ceil(1.0 / (fs_hz * max_step_s) - 1e-9))
    return 1.0 / (n * fs_hz), n


def record_step(twin: TwinModel, options: SimOptions, fs_hz: float) -> tuple[SimOptions, int]:
    """options at the simulation step for a record at fs_hz (:func:`sim_step` no longer than
    options' own step and 5 ms), and n, the simulation steps per record sample. synthesize and
    validate both simulate so: every record sample is a simulation sample."""
    dt, n = sim_step(fs_hz, min(MAX_SIM_STEP_S, options.timestep(twin)))
    return dataclasses.replace(options, timestep_s=dt), n


def synthesize(twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
               profile: SpinProfile | None = None, sensor: SensorModel | None = None,
               options: SimOptions | None = None) -> Synthetic:
    """A synthetic accelerometer record of the twin through the sensor model.

    The twin is simulated at a step of 1/(n fs) no larger than options.timestep_s (and 5 ms), and
    the record takes every n-th sample: the accelerometer is read exactly at the sample instants,
    with no interpolation error. The simulated acceleration holds the spin frequency, its low
    harmonics and the 1-3 Hz suspension modes, all far below fs/2 at the rates allowed (the spin
    frequency must stay below fs/2), so point sampling is what an ideal anti-aliased DAQ records.
    """
    from twin.sim.simulation import SimOptions, simulate

    sensor = sensor or SensorModel()
    profile = profile or SpinProfile(kind="updown", duration_s=20.0)
    options = options or SimOptions()
    top_hz = float(np.max(profile.omega(np.linspace(0, profile.duration_s, 2001)))) / (2 * math.pi)
    if top_hz >= sensor.fs_hz / 2:
        raise InputError(f"sample rate {sensor.fs_hz:g} Hz is too low for the spin frequency {top_hz:.3g} Hz "
                         f"(Nyquist: fs must exceed {2 * top_hz:.3g} Hz)")
    options, n = record_step(twin, options, sensor.fs_hz)
    traj = simulate(twin, design or twin.design, machine, profile, options)[0]  # None: the default machine
    idx = np.arange(0, traj.t.size, n)
    t = traj.t[idx]  # every n-th simulation sample: sample k of the record is at k / fs
    acc, clipped = sensor.read(traj.acc[idx], gravity_in_acc=bool(np.any(twin.gravity_vector(options.gravity))))
    rec = Record(t=t, acc=acc, fs_hz=sensor.fs_hz, source="synthetic")
    return Synthetic(record=rec, x_m=traj.x[idx], z_m=traj.z[idx], rpm=traj.spin[idx] / RPM,
                     clipped=clipped, trajectory=traj)
