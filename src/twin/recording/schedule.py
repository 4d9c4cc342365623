"""The span a semi-active run's schedule acts in, and the speeds it switched at: what its
dampers' column of charts is zoomed on (`simulation.simulation_views`)."""

from __future__ import annotations

import numpy as np

from twin.core.profiles import RPM
from twin.recording import charts


def same_schedule(control) -> bool:
    """Whether every controlled damper ran the same command and state (their lines coincide)."""
    series = list(control.values())
    return all(np.array_equal(series[0][k], s[k]) for s in series[1:] for k in ("u", "s", "c_Ns_per_m"))


def schedule_span(traj, share: float = 0.6) -> tuple[float, float] | None:
    """The time span the controlled dampers' schedule acts in (command u on), widened by half its
    length on both sides, then to a span the viewer's time axis labels (`charts.readable_range`:
    0-0.9 s becomes 0-1 s); None where it spans more than `share` of the run (nothing to zoom on)
    or nothing is controlled."""
    if not traj.control:
        return None
    t = np.asarray(traj.t, float)
    on = np.zeros(len(t), bool)
    for series in traj.control.values():
        on |= np.asarray(series["u"], float) > 1e-9
    if not on.any():
        return None
    a, b = float(t[on][0]), float(t[on][-1])
    pad = 0.5 * max(b - a, float(t[1] - t[0]) if len(t) > 1 else 0.1)
    lo, hi = max(float(t[0]), a - pad), min(float(t[-1]), b + pad)
    lo, hi = charts.readable_range(lo, hi, edge=0.0) or (lo, hi)
    lo, hi = max(float(t[0]), lo), min(float(t[-1]), hi)
    return (float(lo), float(hi)) if hi - lo <= share * (float(t[-1]) - float(t[0])) else None


def switch_speeds(traj, law: str | None) -> tuple[float, float] | None:
    """The commanded drum speeds (rpm) at which a `schedule` law (it reads the command) first
    switched its dampers on and last switched them off; None for another law."""
    if not traj.control or law != "schedule":
        return None
    on = np.zeros(len(traj.t), bool)
    for series in traj.control.values():
        on |= np.asarray(series["u"], float) > 1e-9
    if not on.any():
        return None
    i, j = np.flatnonzero(on)[[0, -1]]
    t = np.asarray(traj.t, float)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    u = np.max([np.asarray(series["u"], float) for series in traj.control.values()], axis=0)
    # u is the command's mean over the step after its sample: the switch lies inside that step.
    t_on, t_off = t[i] + (1.0 - min(u[i], 1.0)) * dt, t[j] + min(u[j], 1.0) * dt
    rpm = np.asarray(traj.spin_command, float) / RPM
    return float(np.interp(t_on, t, rpm)), float(np.interp(t_off, t, rpm))
