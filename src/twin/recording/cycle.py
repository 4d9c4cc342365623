"""The spin cycle in the viewer, on its own timeline: each measurement's torque with the fitted
once-per-turn ripple and the drum speed, the estimates against the truth, each decision, and the spin
the cycle ends with (its drum speed, the tub's motion, the stepping margin). A drive record's estimate
(`twin unbalance --record`) is the same picture with one measurement and no spin."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.encodings import TimeRange

from twin.core.errors import InputError
from twin.recording.files import RrdFile, check_path, log_series, md_table, open_viewer

CYCLE_TIMELINE = "cycle_time"  # s from the cycle's start: measurements, tumbles and the spin one after another
TORQUE, FIT, ONCE, SPEED = (150, 150, 150), (220, 60, 40), (40, 90, 220), (40, 40, 40)
ESTIMATE, TRUTH = (220, 60, 40), (40, 40, 40)


def _series(origin: str, name: str, span: tuple[float, float]) -> rrb.TimeSeriesView:
    """A time-series view that holds its data wherever the time cursor stands, its axis on span (s)."""
    whole = rrb.VisibleTimeRange(CYCLE_TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.infinite())
    axis = rrb.archetypes.TimeAxis(view_range=TimeRange(start=rrb.TimeRangeBoundary.absolute(seconds=span[0]),
                                                        end=rrb.TimeRangeBoundary.absolute(seconds=span[1])))
    return rrb.TimeSeriesView(origin=origin, name=name, time_ranges=whole, axis_x=axis)


def _layout(spin: bool, measured_s: float, end_s: float) -> rrb.Container:
    """The measurements' views on the cycle from 0 to measured_s, the spin's from there to end_s."""
    whole, tail = (0.0, end_s), (measured_s, end_s)
    left = [_series("/drive/torque", "Drive torque [N m]: measured grey, fit red, once per turn blue", (0.0, measured_s)),
            _series("/drive/speed", "Drum speed [rpm]: each measurement and the spin, black", whole),
            _series("/estimate", "Unbalance [kg]: estimate red (+- 1 sigma), truth black", (0.0, measured_s))]
    right = [rrb.TextLogView(origin="/decision", name="Decisions")]
    if spin:
        right += [_series("/spin/displacement", "Spin: tub displacement [mm]: x red, z blue", tail),
                  _series("/spin/margin", "Spin: stepping margin [N], green", tail)]
    right.append(rrb.TextDocumentView(origin="/report", name="Report"))
    return rrb.Horizontal(rrb.Vertical(*left), rrb.Vertical(*right), column_shares=[3, 2])


def _log_measurement(rec, est, offset: float, label: str) -> float:
    """One measurement's series at cycle time offset + the record's time; returns its end."""
    from twin.measurement import torque_ripple as tr

    raw = est.raw
    record = raw.record
    t = record.t - record.t[0]
    psi = tr.drum_angle(t, record.speed_rpm)
    plateau = raw.spans.plateau
    m = plateau.mask
    tl = CYCLE_TIMELINE
    log_series(rec, f"drive/torque/{label}/measured", offset + t, record.torque_Nm, f"torque {label}", [TORQUE], tl,
               width=1.0)
    log_series(rec, f"drive/torque/{label}/fit", offset + t[m], raw.ripple.curve(t[m], psi[m]), f"fit {label}", [FIT], tl)
    log_series(rec, f"drive/torque/{label}/once_per_turn", offset + t[m], raw.ripple.curve(t[m], psi[m], once_only=True),
               f"once per turn {label}", [ONCE], tl, width=1.0)
    log_series(rec, f"drive/speed/{label}", offset + t, record.speed_rpm, f"speed {label}", [SPEED], tl, width=1.0)
    return offset + float(t[-1])


def _points(rec, path: str, t, values, names_, colors, size: float) -> None:
    values = np.asarray(values, float)
    rec.log(path, rr.SeriesPoints(names=names_, colors=colors, marker_sizes=[size] * len(names_)), static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn(CYCLE_TIMELINE, duration=np.asarray(t, float))],
                     columns=rr.Scalars.columns(scalars=values))


def _log_estimate(rec, times, values, sigmas, truth) -> None:
    """Each estimate as a point with its +-sigma (no line joins measurements of different loads), and
    the truth as one segment per measurement."""
    times, values, sigmas = (np.asarray(x, float) for x in (times, values, sigmas))
    if times.size:
        _points(rec, "estimate/unbalance", times, values, ["estimate [kg]"], [ESTIMATE], 6.0)
        _points(rec, "estimate/band", times, np.column_stack([values - sigmas, values + sigmas]),
                ["estimate - sigma", "estimate + sigma"], [(240, 160, 150), (240, 160, 150)], 3.0)
    for k, (t0, t1, value) in enumerate(truth or ()):
        log_series(rec, f"estimate/truth/try{k}", [t0, t1], [value, value], f"truth try{k} [kg]", [TRUTH],
                   CYCLE_TIMELINE)


def record_unbalance(path: str | Path, est, spawn: bool = False) -> Path:
    """A drive record's estimate (twin.measurement.unbalance.UnbalanceEstimate) as a rerun recording:
    the torque with the fitted ripple over the plateau, the speed, and the estimate with its sigma."""
    check = check_path(path, "recording")
    if est is None or getattr(est, "raw", None) is None:
        raise InputError("record_unbalance needs an UnbalanceEstimate")
    span = float(est.raw.record.t[-1] - est.raw.record.t[0])
    with RrdFile(check, "recording", _layout(False, span, span), CYCLE_TIMELINE, "unbalance estimate") as rec:
        end = _log_measurement(rec, est, 0.0, "record")
        _log_estimate(rec, [end], [est.unbalance_kg], [est.unbalance_kg_sigma], ())
        rec.set_time(CYCLE_TIMELINE, duration=end)
        rec.log("decision", rr.TextLog(_estimate_line(est)))
        rec.log("report", rr.TextDocument(_estimate_report(est), media_type=rr.MediaType.MARKDOWN), static=True)
    if spawn:
        open_viewer(check)
    return check


def _estimate_line(est) -> str:
    return (f"unbalance {est.unbalance_kg:.4f} +- {est.unbalance_kg_sigma:.4f} kg ({est.unbalance_kg_m:.5f} kg m) at "
            f"{est.raw.plateau_rpm:.1f} rpm; bias gain {est.gain:.4f} corrected"
            + (f"; inertia {est.inertia_kg_m2:.4f} kg m^2" if est.inertia_kg_m2 is not None else ""))


def _estimate_report(est, title: str = "# Unbalance from the drive's signals") -> str:
    rows = {"unbalance [kg]": est.unbalance_kg, "sigma [kg]": est.unbalance_kg_sigma,
            "unbalance [kg m]": est.unbalance_kg_m, "angle at the start [deg]": math.degrees(est.angle_rad),
            "plateau [rpm]": est.raw.plateau_rpm, "sticking speed [rpm]": est.sticking_rpm,
            "bias gain (twin)": est.gain, "raw unbalance [kg m]": est.raw.unbalance_kg_m}
    if est.inertia_kg_m2 is not None:
        rows |= {"inertia [kg m^2]": est.inertia_kg_m2, "inertia sigma [kg m^2]": est.inertia_kg_m2_sigma}
    return "\n".join([title, "", md_table(rows), "",
                      "Grey: the torque as the drive read it; red: the fit over the plateau (mean, drift, once and "
                      "twice per turn); blue: its mean and once-per-turn part alone, the unbalance's weight m_u g r."])


def record_cycle(path: str | Path, cycle, plant, spawn: bool = False) -> Path:
    """One load's spin cycle (twin.studies.cycle.Cycle on its Plant) as a rerun recording, on the
    `cycle_time` timeline: each measurement in turn (a tumble of TUMBLE_S between them), the estimate
    against the truth after each, the decisions as a log, and the spin (simulated again here for its
    motion) after the last."""
    from twin.studies.cycle import TUMBLE_S

    check = check_path(path, "recording")
    spin = cycle.spin is not None
    measured = (len(cycle.measured) * plant.measurement.duration_s + max(0, len(cycle.measured) - 1) * TUMBLE_S)
    end = measured + (plant.spin_profile.duration_s if spin else 0.0)
    with RrdFile(check, "recording", _layout(spin, max(measured, 1.0), max(end, 1.0)), CYCLE_TIMELINE,
                 "spin cycle") as rec:
        clock = 0.0
        times, values, sigmas, truth = [], [], [], []
        lines = []
        n = len(cycle.measured)
        for k, m in enumerate(cycle.measured):
            if k:
                clock += TUMBLE_S
            start = clock
            then = ": below the policy's top speed, redistribute" if k < n - 1 else ""
            if m.estimate is not None:
                clock = _log_measurement(rec, m.estimate, clock, f"try{k}")
                times.append(clock)
                values.append(m.estimate.unbalance_kg)
                sigmas.append(m.estimate.unbalance_kg_sigma)
                lines.append((clock, f"try {k}: " + _estimate_line(m.estimate) + f"; truth {m.load.mass_kg:.4f} kg{then}"))
            else:
                clock += plant.measurement.duration_s
                lines.append((clock, f"try {k}: the record was refused ({m.refused}){then}"))
            truth.append((start, clock, m.load.mass_kg))
        decided = (f"spin to {cycle.top_rpm:.0f} rpm" if cycle.top_rpm > 0 else "no safe speed: no spin (unbalance error)")
        why = f" after {cycle.redistributions} redistribution(s)" if cycle.redistributions else ""
        lines.append((clock, f"decision{why}: {decided}"))
        _log_estimate(rec, times, values, sigmas, truth)
        for at, text in lines:
            rec.set_time(CYCLE_TIMELINE, duration=at)
            rec.log("decision", rr.TextLog(text))
        report_rows = {"first load [kg]": cycle.first.mass_kg, "spun load [kg]": cycle.final.mass_kg,
                       "redistributions": cycle.redistributions, "top speed [rpm]": cycle.top_rpm}
        if spin:
            traj = _spin_trajectory(plant, cycle)
            t = clock + traj.t
            log_series(rec, "spin/displacement", t, 1e3 * np.column_stack([traj.x, traj.z]), ["x [mm]", "z [mm]"],
                       [(220, 60, 40), (40, 90, 220)], CYCLE_TIMELINE)
            from twin.core.metrics import stepping_margin

            margin = stepping_margin(traj.f_hor, traj.f_ver, traj.machine.machine_mass_kg, traj.machine.friction)
            log_series(rec, "spin/margin", t, margin, "stepping margin [N]", [(0, 150, 110)], CYCLE_TIMELINE)
            log_series(rec, "drive/speed/spin", t, traj.spin * 60 / (2 * math.pi), "speed spin", [SPEED], CYCLE_TIMELINE,
                       width=1.0)
            s = cycle.spin
            report_rows |= {"walked": s.walked, "lifted a foot": s.lifted, "struck the cabinet": s.struck,
                            "spin problems": ", ".join(s.problems) or "none"}
            rec.set_time(CYCLE_TIMELINE, duration=float(t[-1]))
            rec.log("decision", rr.TextLog("spin: " + (", ".join(s.problems) or "safe")))
        report = ["# Spin cycle", "", md_table(report_rows), "",
                  f"Measurements {plant.measurement.duration_s:g} s each, a tumble of {TUMBLE_S:g} s before each "
                  f"re-measurement; safe map: {plant.safe_map().source if cycle.measured else 'not read'}."]
        rec.log("report", rr.TextDocument("\n".join(report), media_type=rr.MediaType.MARKDOWN), static=True)
    if spawn:
        open_viewer(check)
    return check


def _spin_trajectory(plant, cycle):
    from twin.sim.simulation import simulate

    profile = plant.spin_profile.replace(rpm=cycle.top_rpm)
    return simulate(plant.twin, plant.design, plant.machine_of(cycle.final), profile, plant.options)[0]
