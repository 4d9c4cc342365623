"""The semi-active dampers' commands: the schedule (known before the run) and the amplitude feedback
law (what a controller on the machine would do with its sensors), plus each damper's series.

Schedule: u = 1 while the profile's commanded drum speed lies in [on_rpm, off_rpm] (for an
up-hold-down profile on the way down too). MuJoCo holds a control constant over a step, so a step
carries the share of it the law is on (SUBSAMPLES points per step): a switch between two steps
acts at its own time to first order, not at the next step boundary (with it, RK4 at 5 ms is
within 0.37 % of the reference on every measure: scripts/semiactive_study.py --convergence).

Amplitude feedback (law `amplitude`), from what a controller senses, sampled every
round(1 / (sample_hz dt)) steps:
  1. the tub accelerometer's x and z, high-passed (first order, HP_HZ) to drop gravity and bias;
  2. integrated twice by leaky integrators (each a first-order low-pass at HP_HZ, rectangle rule):
     a causal displacement estimate, good well above HP_HZ. At 1.5 Hz (the paper's chain's
     high-pass) it tracks the true amplitude of a 900 rpm spin-up to about 15 % from 1 s on; a
     0.3 Hz corner let the spin-up's slow content through and overestimated it up to 8x;
  3. its amplitude: the largest |(x, z)| estimate, held and decaying with HOLD_S;
  4. hysteresis: the command switches on when the amplitude reaches on_mm, off when it falls to
     off_mm, and acts delay_s after the sample (rounded to whole steps, at least one: the reading
     of a step is made during it).
The drum speed (the encoder) gates it: below MIN_RPM the damper stays off (nothing to sense).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from twin.core.profiles import RPM, SpinProfile
from twin.model.control import PREFIX, Control

SUBSAMPLES = 16  # points per step at which the schedule is evaluated (the step's share of "on")
HP_HZ = 1.5  # Hz, the estimator's high-pass and leaky-integrator corner
HOLD_S = 0.2  # s, the amplitude's decay time once it stops growing
MIN_RPM = 10.0  # rpm, below this the amplitude law keeps the dampers off


def params_of(model: mujoco.MjModel, control: Control) -> dict[str, float]:
    """A compiled model's law parameters (its twin:control numerics: the design's values)."""
    out = {}
    for name, _ in control.params:
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, PREFIX + name)
        out[name] = float(model.numeric_data[model.numeric_adr[i]])
    return out


def schedule_on(params: dict[str, float], profile: SpinProfile, t: np.ndarray) -> np.ndarray:
    """1.0 where the schedule is on at times t, else 0.0."""
    rpm = np.abs(profile.omega(t)) / RPM
    return ((rpm >= params["on_rpm"]) & (rpm <= params["off_rpm"])).astype(float)


def schedule_command(params: dict[str, float], profile: SpinProfile, nstep: int, dt: float) -> np.ndarray:
    """The command of each step (nstep,): the share of [k dt, (k + 1) dt) the schedule is on."""
    frac = (np.arange(SUBSAMPLES) + 0.5) / SUBSAMPLES
    t = (np.arange(nstep)[:, None] + frac[None, :]) * dt
    return schedule_on(params, profile, t).mean(axis=1)


def commands(model: mujoco.MjModel, control: Control | None, profile: SpinProfile, nstep: int,
             dt: float) -> dict[str, np.ndarray]:
    """The precomputed command of each controlled damper's actuator (by actuator name); empty for
    no control, and for a feedback law (twin.sim.feedback computes it during the run)."""
    if control is None or control.feedback:
        return {}
    u = schedule_command(params_of(model, control), profile, nstep, dt)
    return {a: u for a in control.actuators}


@dataclasses.dataclass(frozen=True)
class Timing:
    """The amplitude law's sampling as it runs: steps per sample and steps of delay."""

    every: int
    delay: int

    @classmethod
    def of(cls, params: dict[str, float], dt: float) -> "Timing":
        return cls(max(1, int(round(1.0 / (params["sample_hz"] * dt)))), max(1, int(round(params["delay_s"] / dt))))


class Amplitude:
    """The amplitude law for n washers at once (vectorised); call step() at every sample."""

    def __init__(self, params: list[dict[str, float]], dt: float):
        self.n = len(params)
        timings = {Timing.of(p, dt) for p in params}
        if len(timings) != 1:
            raise ValueError("washers stepped together must share sample_hz and delay_s (in steps)")
        self.timing = timings.pop()
        ts = self.timing.every * dt
        self.ts = ts
        self.on = np.array([p["on_mm"] for p in params]) * 1e-3
        self.off = np.array([p["off_mm"] for p in params]) * 1e-3
        self.hp = 1.0 / (1.0 + 2 * math.pi * HP_HZ * ts)  # backward-difference first-order high-pass
        self.leak = math.exp(-2 * math.pi * HP_HZ * ts)
        self.hold = math.exp(-ts / HOLD_S)
        self.prev = None
        self.a_hp = np.zeros((self.n, 2))
        self.v = np.zeros((self.n, 2))
        self.x = np.zeros((self.n, 2))
        self.amp = np.zeros(self.n)
        self.u = np.zeros(self.n)

    def step(self, acc_xz: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """The new command (n,) from one sample of the accelerometer (n, 2) (m/s^2) and drum speed (rad/s)."""
        if self.prev is None:
            self.prev = acc_xz.copy()
        self.a_hp = self.hp * (self.a_hp + acc_xz - self.prev)
        self.prev = acc_xz.copy()
        self.v = self.leak * self.v + self.ts * self.a_hp
        self.x = self.leak * self.x + self.ts * self.v
        self.amp = np.maximum(np.hypot(self.x[:, 0], self.x[:, 1]), self.amp * self.hold)
        self.u = np.where(self.amp >= self.on, 1.0, np.where(self.amp <= self.off, 0.0, self.u))
        self.u = np.where(np.abs(speed) < MIN_RPM * RPM, 0.0, self.u)
        return self.u
