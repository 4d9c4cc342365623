"""Validation: the twin driven with the spin profile estimated from a record, put through the same
chain, and set beside the measured measures (Table 2)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from scipy import interpolate

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Windows, compute_metrics
from twin.core.profiles import RPM, SpinProfile
from twin.measurement import signals
from twin.measurement.estimate import Estimate, estimate
from twin.measurement.record import Record
from twin.measurement.sensor import record_step

if TYPE_CHECKING:
    from twin.model.twin_model import TwinModel
    from twin.sim.simulation import SimOptions
    from twin.sim.simulation import Trajectory


PROFILE_STEP_S = 0.05  # spacing of the table profile built from an estimated rpm(t)


def _edge_slope(t: np.ndarray, rpm: np.ndarray) -> float:
    """Least-squares slope (rpm/s) of a short stretch of the estimate."""
    if t.size < 2:
        return 0.0
    return float(np.polyfit(t - t[0], rpm, 1)[0])


def profile_from_estimate(est: Estimate, step_s: float = PROFILE_STEP_S, fill_s: float = 0.5) -> SpinProfile:
    """A table spin profile (time from the record's start) through the valid estimated rpm(t).

    Gaps inside the valid range are bridged linearly. Before the first valid sample (the drum
    below 1.5 Hz, or too weak a signal) the speed is filled by a ramp from rest: the slope of the
    first fill_s of valid estimate is extended back to 0 rpm, and 0 rpm before that; if that ramp
    would start before the record, a straight line from 0 rpm at the record's start is used. After
    the last valid sample the same is done forward when the drum is slowing (coast to rest along the
    last slope, then 0); a drum still speeding up or holding keeps its last speed. Points every step_s.
    """
    t = est.t - est.t[0]
    ok = est.valid
    tv, wv = t[ok], est.rpm[ok]
    end = float(t[-1])
    n_fill = max(2, int(round(fill_s * est.record.fs_hz)))
    times, rpms = [], []
    s0 = _edge_slope(tv[:n_fill], wv[:n_fill])
    t_rest = tv[0] - wv[0] / s0 if s0 > 0 else 0.0
    if t_rest > 0:
        times += [0.0, t_rest]
        rpms += [0.0, 0.0]
    else:
        times.append(0.0)
        rpms.append(0.0)
    grid = np.arange(tv[0], tv[-1], step_s)
    times += list(grid) + [float(tv[-1])]
    rpms += list(np.interp(grid, tv, wv)) + [float(wv[-1])]
    s1 = _edge_slope(tv[-n_fill:], wv[-n_fill:])
    t_stop = tv[-1] - wv[-1] / s1 if s1 < 0 else end
    if t_stop < end:
        times += [t_stop, end]
        rpms += [0.0, 0.0]
    elif end > tv[-1]:  # still coasting at the record's end (slope extended), or holding speed
        times.append(end)
        rpms.append(float(wv[-1] + s1 * (end - tv[-1])) if s1 < 0 else float(wv[-1]))
    times, rpms = np.asarray(times), np.asarray(rpms)
    keep = np.concatenate(([True], np.diff(times) > 1e-9))
    return SpinProfile(kind="table", rpm=float(np.max(rpms)), duration_s=end, times_s=tuple(times[keep]),
                       rpms=tuple(np.maximum(rpms[keep], 0.0)), source=f"estimated from {est.record.source}")


@dataclasses.dataclass(frozen=True)
class Validation:
    """The twin beside the measurement, like with like: rows of (key, twin, measurement,
    |twin - measurement|, twin_true), where twin is the twin's simulated accelerometer put through
    the same chain and windows as the record (twin_estimate) and twin_true its exact measures
    (twin_metrics, for reference: what the chain cannot see, such as the x mode, shows as the
    difference between the two twin columns)."""

    estimate: Estimate
    profile: SpinProfile
    trajectory: Trajectory
    twin_metrics: Metrics
    twin_estimate: Estimate | None  # None when the twin diverged
    rows: tuple[tuple[str, float, float, float, float], ...]
    twin_rpm_steady: float

    @property
    def ok(self) -> bool:
        return self.trajectory.ok

    def as_dict(self) -> dict:
        te = self.twin_estimate
        return {
            "measurement": self.estimate.as_dict(),
            "profile": {**self.profile.as_dict(), "t_s": list(self.profile.times_s), "rpm": list(self.profile.rpms)},
            "design": self.trajectory.design.as_dict(),
            "machine": self.trajectory.machine.as_dict(),
            "status": self.trajectory.status,
            "message": self.trajectory.message,
            "simulation_step_s": float(self.trajectory.t[1] - self.trajectory.t[0]),
            "twin_metrics": self.twin_metrics.as_dict(),
            "twin_through_chain": None if te is None else {"metrics": te.metrics, "spin": te.spin,
                                                           "gain_at_steady_speed": te.chain_gain},
            "table": [{"measure": k, "twin": a, "measurement": b, "abs_error": e, "twin_true": c}
                      for k, a, b, e, c in self.rows],
        }


def validate(record: Record, twin: TwinModel, design: Design | None = None, machine: Machine | None = None,
             options: SimOptions | None = None, **estimate_kwargs) -> Validation:
    """Estimate the record, simulate the twin driven by the estimated spin profile, put the twin's
    accelerometer through the same chain and windows, and compare the Table-2 measures (twin time =
    record time - record start).

    estimate_kwargs go to :func:`estimate` (windows, chains, speed axis).
    """
    return validate_estimate(estimate(record, **estimate_kwargs), twin, design, machine, options)


def twin_through_chain(est: Estimate, traj: Trajectory) -> Estimate:
    """The twin's run measured like the record: its accelerometer (Trajectory.acc, no gravity and no
    noise: the chain's high-pass removes the one, and the other is the record's) at the record's
    sample instants, through est's chain, frequency chain, speed axis and windows. The twin is to
    be simulated at a step dividing the record's (see validate_estimate), so the instants are
    simulation samples; a cubic spline takes them (exactly, at shared instants) and bridges a
    record whose stamps are slightly uneven. Raises InputError where the twin cannot be measured so.
    """
    rec = est.record
    t = rec.t - rec.t[0]
    dt = float(traj.t[1] - traj.t[0])
    if traj.t[-1] < t[-1] - dt / 2:
        raise InputError(f"the twin cannot be put through the chain like the record: its run ends at "
                         f"{traj.t[-1]:.6g} s, before the record's {t[-1]:.6g} s")
    acc = interpolate.CubicSpline(traj.t, traj.acc, axis=0)(np.minimum(t, traj.t[-1]))
    twin_rec = Record(t=rec.t, acc=acc, fs_hz=rec.fs_hz, source="twin (simulated accelerometer)",
                      checks={"note": "simulated, not checked"})
    try:
        return estimate(twin_rec, transient=est.transient_s, steady=est.steady_s, chain=est.chain,
                        freq_chain=est.freq_chain, speed_axis=est.speed_axis)
    except InputError as e:
        raise InputError(f"the twin cannot be put through the chain like the record: {e}") from None


def validate_estimate(est: Estimate, twin: TwinModel, design: Design | None = None,
                      machine: Machine | None = None, options: SimOptions | None = None) -> Validation:
    """:func:`validate` for a record already estimated. The twin is simulated at 1/(n fs), the
    largest such step no longer than options.timestep_s (and 5 ms), as synthesize does."""
    from twin.sim.simulation import SimOptions, simulate

    profile = profile_from_estimate(est)
    options = record_step(twin, options or SimOptions(), est.record.fs_hz)[0]
    traj = simulate(twin, design or twin.design, machine, profile, options)[0]  # None: the default machine
    t0 = float(est.t[0])
    windows = Windows(transient=tuple(w - t0 for w in est.transient_s),
                      steady=tuple(min(w - t0, profile.duration_s) for w in est.steady_s))
    tm = compute_metrics(traj, windows)
    in_st = (traj.t >= windows.steady[0] - 1e-9) & (traj.t <= windows.steady[1] + 1e-9)
    nan = float("nan")
    twin_rpm = float(np.mean(traj.spin[in_st]) / RPM) if traj.ok else nan
    te = twin_through_chain(est, traj) if traj.ok else None
    chain_m = te.metrics if te is not None else dict.fromkeys(signals.TABLE2_KEYS, nan)
    rows = [(k, float(chain_m[k]), float(est.metrics[k]), abs(float(chain_m[k]) - float(est.metrics[k])),
             float(getattr(tm, k))) for k in signals.TABLE2_KEYS]
    rpm_chain = te.spin["rpm_steady"] if te is not None else nan
    rows.append(("rpm_steady", rpm_chain, est.spin["rpm_steady"], abs(rpm_chain - est.spin["rpm_steady"]), twin_rpm))
    return Validation(estimate=est, profile=profile, trajectory=traj, twin_metrics=tm, twin_estimate=te,
                      rows=tuple(rows), twin_rpm_steady=twin_rpm)
