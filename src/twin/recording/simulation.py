"""Simulation recordings: the 3D scene, the time series and the report of one run."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.core import criteria, names
from twin.core.metrics import (CRITERIA_KEYS, FLAG_KEYS, METRIC_KEYS, Metrics, Windows, compute_metrics,
                                stepping_margin, yaw_angles)
from twin.core.profiles import RPM
from twin.model.contract import touch_sensor
from twin.recording import charts
from twin.recording.files import (GREY, RED, SIM_TIMELINE, RrdFile, check_path, label_of, log_series, md_table,
                                  open_viewer, values_of)
from twin.recording.above import TopView, feet_of, log_above, title as top_title
from twin.recording.palette import (CONTROL_COLORS, DAMPER_COLORS, FOOT_COLORS, GREEN, HIDDEN_LEGEND, LIGHT_GREY,
                                    LINE_BLUE, LINE_GREY, LINE_RED, ORANGE, PURPLE, SPRING_COLORS, key, short)
from twin.recording.scene import log_scene, eye
from twin.recording.schedule import same_schedule, schedule_span, switch_speeds


def _window_level(t, y_mm, window, closed: bool) -> float:
    a, b = window
    m = (t >= a - 1e-9) & ((t <= b + 1e-9) if closed else (t < b - 1e-9))
    v = y_mm[m][np.isfinite(y_mm[m])]
    return float(np.max(np.abs(v))) if v.size and np.max(np.abs(v)) > 0 else 1.0


def _log_plots(rec, traj, windows: Windows, prefix: str, timeline: str, kinds: Mapping[str, str] | None = None,
               law: str | None = None) -> None:
    t = traj.t

    def line(path, values, names_, color, width=1.5, times=t):
        colors = [color] * (len(names_) if isinstance(names_, list) else 1)
        log_series(rec, f"{prefix}plots/{path}", times, values, names_, colors, timeline, width)

    x_mm, z_mm = traj.x * 1e3, traj.z * 1e3
    radial_mm = np.hypot(traj.x, traj.z) * 1e3
    line("displacement/x", x_mm, "x [mm]", LINE_RED)
    line("displacement/z", z_mm, "z [mm]", LINE_BLUE)
    line("displacement/radial", radial_mm, "radial sqrt(x²+z²) [mm]", LINE_GREY)
    # Windows: a bracket (top and bottom line) over each window's time span at its largest excursion.
    t_end = float(t[-1])
    for wname, win, closed, color in (("transient", windows.transient, False, ORANGE),
                                      ("steady", windows.steady, True, GREEN)):
        a, b = float(win[0]), min(float(win[1]), t_end)
        level = _window_level(t, radial_mm, win, closed)
        line(f"displacement/{wname}_window", [[level, -level], [level, -level]],
             [f"{wname} window {a:g}-{b:g} s"] * 2, color, width=3.0, times=[a, b])
    line("spin/rpm", traj.spin / RPM, "drum speed [rpm]", LINE_BLUE)
    line("spin/command", traj.spin_command / RPM, "command [rpm]", LIGHT_GREY, width=1.0)
    line("force/f_hor", traj.f_hor, "f_hor [N]", LINE_RED)
    line("force/f_ver", traj.f_ver, "f_ver (down +) [N]", LINE_BLUE)
    margin = stepping_margin(traj.f_hor, traj.f_ver, traj.machine.machine_mass_kg, traj.machine.friction)
    line("stepping/margin", margin, "stepping margin [N]", PURPLE)
    line("stepping/zero", [0.0, 0.0], "0 = cabinet steps", RED, width=1.0, times=[float(t[0]), t_end])
    count = {"spring": 0, "damper": 0}
    for j, e in enumerate(traj.elements):
        kind = (kinds or {}).get(e, "damper" if "damp" in e.lower() else "spring")
        palette = SPRING_COLORS if kind == "spring" else DAMPER_COLORS
        line(f"tension/{e}", traj.tension[:, j], f"{e} [N]", palette[count[kind] % len(palette)])
        count[kind] += 1
    same = same_schedule(traj.control) if traj.control else False
    for j, (d, series) in enumerate(traj.control.items()):  # semi-active dampers
        tone = CONTROL_COLORS[0 if same else j % len(CONTROL_COLORS)][0]
        line(f"control/{d}_u", series["u"], f"{d} command u", LIGHT_GREY, width=1.0)
        line(f"control/{d}_s", series["s"], f"{d} state s", tone)
        line(f"damping/{d}", series["c_Ns_per_m"], f"{d} c(t) [N s/m]", tone)
        line(f"power/{d}", series["power_W"], f"{d} dissipated power [W]", tone)
    speeds = switch_speeds(traj, law)
    if speeds:  # the drum speeds the schedule switched at, over the span it acts in
        span = schedule_span(traj) or (float(t[0]), t_end)
        for what, rpm in zip(("on", "off"), speeds):
            line(f"schedule/{what}", [rpm, rpm], f"u {what} at {rpm:.0f} rpm", CONTROL_COLORS[0][0], width=1.0,
                 times=list(span))
    _log_feet(rec, traj, prefix, timeline, line)


def _log_feet(rec, traj, prefix: str, timeline: str, line) -> None:
    """A cabinet on feet, or with feet the 3D criteria judge: the 3D margins over time, and on a free
    cabinet its footprint seen from above, its slide and yaw and each foot's normal force."""
    ex, t = traj.extra, traj.t
    if "cabinet_load_N" in ex:
        got = criteria.margins(ex["feet_xy_m"], ex["cabinet_load_N"], ex["cabinet_load_Nm"], traj.machine.friction)
        for name, label, color in (("translational_margin_N", "translational margin [N]", ORANGE),
                                   ("rotational_margin_Nm", "rotational margin [N m]", LINE_BLUE),
                                   ("lift_margin_N", "lift margin (least foot share) [N]", GREEN)):
            line(f"criteria/{name}", got[name], label, color)
        line("criteria/zero", [0.0, 0.0], "0 = the criterion fails", RED, width=1.0, times=[float(t[0]), float(t[-1])])
    cab = ex.get(names.SENSOR_CABINET_POS)
    if cab is None:
        return
    path_mm = 1e3 * (cab[:, :2] - cab[0, :2])
    line("cabinet/slide", np.hypot(path_mm[:, 0], path_mm[:, 1]), "slide [mm]", PURPLE)
    q = ex.get(names.SENSOR_CABINET_QUAT)
    if q is not None:
        line("cabinet/yaw", np.degrees(yaw_angles(q)), "yaw [deg]", LINE_BLUE)
    feet = feet_of(traj)
    for k, foot in enumerate(feet):
        touch = ex.get(touch_sensor(foot))
        if touch is not None:
            line(f"feet/{foot}", touch, f"{foot} normal force [N]", FOOT_COLORS[k % len(FOOT_COLORS)][0])
    if feet:
        log_above(rec, traj, feet, prefix, timeline)


def _simulation_report(twin, traj, metrics: Metrics, windows: Windows, notes: list[str],
                       units: Mapping[str, str] | None) -> str:
    status = "OK" if traj.ok else "DIVERGED"
    if traj.ok and metrics.status != "ok":  # a clean run without measures (no_motion)
        status = metrics.status.upper()
    out = [f"# Simulation: {status}", ""]
    if not traj.ok:
        out += [f"**DIVERGED**: {traj.message or 'the integration became unstable'}. The metrics are "
                "undefined (NaN) and the plots show the integrator's output, not physics.", ""]
    elif metrics.status != "ok":
        out += [f"**{status}**: {metrics.message or metrics.status}. The metrics are undefined (NaN).", ""]
    dt = float(traj.t[1] - traj.t[0]) if len(traj.t) > 1 else float("nan")
    out += [f"Model: `{getattr(twin, 'where', '?')}`, {len(traj.t)} samples every {dt * 1e3:.4g} ms "
            f"({float(traj.t[-1]):.4g} s).", ""]
    out += ["## Design", "", md_table({label_of(k, units): v for k, v in values_of(traj.design).items()}), ""]
    out += ["## Machine", "", md_table(traj.machine.as_dict()), ""]
    out += ["## Spin profile", "", md_table(traj.profile.as_dict()), ""]
    out += ["## Windows", "", md_table({"transient [s]": f"{windows.transient[0]:g} to {windows.transient[1]:g}",
                                      "steady [s]": f"{windows.steady[0]:g} to {windows.steady[1]:g}"}), ""]
    out += ["## Metrics", "", md_table({k: getattr(metrics, k) for k in METRIC_KEYS}, ("measure", "value")), ""]
    out += _extra_report(metrics)
    if notes:
        out += ["3D scene: " + "; ".join(notes) + ".", ""]
    out += ["Colours of the springs and dampers: red pulls, blue pushes, grey is zero "
            "(scale: the largest |tension| of the run)."]
    return "\n".join(out)


def _extra_report(metrics: Metrics) -> list[str]:
    """The measures beyond the paper's: the 3D stepping criteria (each must stay above 0; the one that
    failed the run is named), then the 3D motion and what the cabinet on its feet did."""
    extra = metrics.extra
    crit = {k: extra[k] for k in CRITERIA_KEYS if k in extra}
    out = []
    if crit:
        failed = ["stepping_margin_N"] * (not metrics.stepping_margin_N > 0) + [k for k, v in crit.items() if not v > 0]
        out += ["## 3D stepping criteria (least over the run; each must stay above 0)", "",
                md_table(crit, ("criterion", "least")), ""]
        if failed:
            out += [f"**The stepping check fails on {', '.join(failed)}** (below 0 in the run).", ""]
    rest = {k: ("yes" if v else "no") if k in FLAG_KEYS and v == v else v
            for k, v in extra.items() if k not in crit}
    if rest:
        out += ["## Other measures (3D motion, the cabinet on its feet)", "", md_table(rest, ("measure", "value")), ""]
    return out


def _plot_values(traj) -> dict[str, list[np.ndarray]]:
    """What each chart of a run plots, in its display unit (for readable y ranges)."""
    margin = stepping_margin(traj.f_hor, traj.f_ver, traj.machine.machine_mass_kg, traj.machine.friction)
    return {"displacement": [traj.x * 1e3, traj.z * 1e3, np.hypot(traj.x, traj.z) * 1e3],
            "spin": [traj.spin / RPM, traj.spin_command / RPM], "force": [traj.f_hor, traj.f_ver],
            "stepping": [margin, np.zeros(1)], "tension": [traj.tension]}


def simulation_views(model, prefix: str = "", name: str = "Simulation", controlled: bool = False,
                     contract=None, traj=None) -> rrb.Container:
    """The layout of a run: the machine framed in 3D with the report and tensions below it, and its
    charts right (each title names the colour of each series; the legends, which rerun draws over
    the data, are hidden). A run with a story of its own gets a third column: semi-active dampers
    (`controlled`) their schedule, damping, drum speed and displacement zoomed on the span the
    schedule acts in (`schedule_span`); a cabinet free on its feet (`contract.cabinet_free`) its
    footprint from above, the 3D criteria, the feet's normal forces and its slide and yaw. Feet the
    3D criteria judge (`contract.feet`) put those margins in a tab beside the stepping margin.
    `traj`: the run, whose values give each chart a y range the viewer labels."""
    p = f"/{prefix}plots"
    values = _plot_values(traj) if traj is not None else {}
    span = schedule_span(traj) if traj is not None and controlled else None

    def chart(what: str, title: str, origin: str | None = None, zoom=None, contents=None) -> rrb.TimeSeriesView:
        axis_x, shown = None, values.get(what)
        if zoom is not None:  # a little beyond the span: a time label on the axis's very edge is not drawn
            edge = 0.02 * (zoom[1] - zoom[0])
            axis_x = rrb.TimeAxis(view_range=rr.TimeRange(
                start=rr.TimeRangeBoundary.absolute(seconds=zoom[0] - edge),
                end=rr.TimeRangeBoundary.absolute(seconds=zoom[1] + edge)))
            inside = (traj.t >= zoom[0]) & (traj.t <= zoom[1])
            shown = [np.asarray(v)[inside] for v in shown] if shown is not None else None
        return rrb.TimeSeriesView(origin=origin or f"{p}/{what}", name=title, plot_legend=HIDDEN_LEGEND,
                                  axis_y=charts.y_axis(*shown) if shown is not None else None, axis_x=axis_x,
                                  **({"contents": contents} if contents else {}))

    displacement = "Tub displacement [mm]: " + key(("x", "red"), ("z", "blue"), ("radial", "grey"))
    if not (controlled or (contract is not None and contract.cabinet_free)):  # a wide column: room for more
        displacement += "; windows: transient orange, steady green"
    spin = "Drum speed [rpm]: " + key(("drum", "blue"), ("command", "grey"))
    tension = chart("tension", "Tension [N]: springs green, dampers orange")
    free = contract is not None and contract.cabinet_free
    judged = contract is not None and bool(contract.feet)
    criteria_view = chart("criteria", "3D criteria margins: " + key(("translation [N]", "orange"),
                                                                     ("rotation [N m]", "blue"), ("lift [N]", "green")))
    left = rrb.Vertical(rrb.Spatial3DView(origin=f"/{prefix}world", name="Machine (3D)", eye_controls=eye(model)),
                        rrb.Tabs(rrb.TextDocumentView(origin=f"/{prefix}report", name="Report"), tension),
                        row_shares=[3, 2])
    stepping = chart("stepping", "Stepping margin [N] (purple; below the red 0 line the cabinet steps)")
    middle = rrb.Vertical(chart("displacement", displacement), chart("spin", spin),
                          chart("force", "Cabinet forces [N]: f_hor red, f_ver (down +) blue"),
                          rrb.Tabs(stepping, criteria_view) if judged and not free else stepping)
    columns = [left, middle]
    if controlled:
        dampers = list(traj.control) if traj is not None else []
        same = traj is not None and same_schedule(traj.control)
        tones = ("all dampers", CONTROL_COLORS[0][1]) if same else None
        colours = key(tones) if same else key(*((d, CONTROL_COLORS[j % len(CONTROL_COLORS)][1])
                                                for j, d in enumerate(dampers)))
        when = f", {span[0]:g}-{span[1]:g} s" if span else ""
        speeds = switch_speeds(traj, contract.control.law if contract is not None and contract.control else None) \
            if traj is not None else None
        at = (f"; switched at {speeds[0]:.0f} and {speeds[1]:.0f} rpm {CONTROL_COLORS[0][1]}" if speeds else
              ", command grey")
        columns.append(rrb.Vertical(
            chart("control", f"Schedule{when}: command u grey, state s ({colours})", zoom=span),
            rrb.Tabs(chart("damping", f"Damping c(t) [N s/m]{when} ({colours})", zoom=span),
                     chart("power", f"Dissipated power [W]{when} ({colours})", zoom=span)),
            chart("spin", f"Drum speed [rpm]{when}: blue{at}", origin=f"{p}/spin", zoom=span,
                  contents=["$origin/rpm", f"{p}/schedule/**"] if speeds else None),
            chart("displacement", f"Tub displacement [mm]{when}: " + key(("x", "red"), ("z", "blue"),
                                                                          ("radial", "grey")),
                  origin=f"{p}/displacement", zoom=span)))
    if free:
        feet = feet_of(traj) if traj is not None else []
        colours = key(*((f, FOOT_COLORS[k % len(FOOT_COLORS)][1]) for k, f in enumerate(short(feet))))
        top = TopView.of(traj, feet) if feet else None
        above = rrb.Spatial2DView(origin=f"/{prefix}above", name=top_title(top) if top else "Cabinet from above [mm]",
                                  **({"visual_bounds": top.chart.bounds} if top else {}))
        columns.append(rrb.Vertical(
            above, criteria_view, chart("feet", f"Feet normal forces [N]: {colours}"),
            chart("cabinet", "Cabinet slide [mm] purple, yaw [deg] blue"), row_shares=[4, 2, 2, 2]))
    shares = [1.0, 1.0] if len(columns) == 2 else [0.8] + [1.1] * (len(columns) - 1)  # the 3D view narrows
    return rrb.Horizontal(*columns, column_shares=shares, name=name)


# The static charts of a run (a tab read on another timeline than the run's, e.g. an optimisation's
# best design): key, title with the legend, and per series (name, colour).
STATIC_CHARTS = (
    ("displacement", "Tub displacement [mm]: x red, z blue, radial grey",
     (("x", (220, 60, 40)), ("z", (40, 110, 220)), ("radial", (90, 90, 90)))),
    ("spin", "Drum speed [rpm]: drum blue, command grey", (("drum", (40, 110, 220)), ("command", GREY[:3]))),
    ("force", "Cabinet forces [N]: f_hor red, f_ver (down +) blue", (("f_hor", (220, 60, 40)), ("f_ver", (40, 110, 220)))),
    ("stepping", "Stepping margin [N] (below 0 the cabinet steps)", (("margin", (120, 60, 160)),)),
)


STATIC_SIZE = (2.6, 1.0)  # the charts' box (wide: they sit in a column of four)
_UNITS = {"displacement": "[mm]", "spin": "[rpm]", "force": "[N]", "stepping": "[N]"}


def best_design_views(model, prefix: str, name: str, eye_controls: rrb.EyeControls3D | None = None) -> rrb.Container:
    """A run's tab whose charts are static (they read on any timeline): the machine in 3D (framed on
    `model`, or by `eye_controls`) and the report left, the charts over the run's time right."""
    view_eye = eye_controls if eye_controls is not None else eye(model)
    left = rrb.Vertical(rrb.Spatial3DView(origin=f"/{prefix}world", name="Machine (3D)", eye_controls=view_eye),
                        rrb.TextDocumentView(origin=f"/{prefix}report", name="Report"), row_shares=[3, 2])
    right = rrb.Vertical(*(rrb.Spatial2DView(origin=f"/{prefix}charts/{key}", name=title,
                                             visual_bounds=charts.bounds(*STATIC_SIZE))
                           for key, title, _ in STATIC_CHARTS))
    return rrb.Horizontal(left, right, column_shares=[1, 1], name=name)


def _log_static_charts(rec, traj, prefix: str) -> None:
    t = np.asarray(traj.t, float)
    values = _plot_values(traj)
    x = charts.Axis("time [s]", float(t[0]), float(t[-1]) if len(t) > 1 else float(t[0]) + 1.0)
    for key, _, series in STATIC_CHARTS:
        ys = values[key][:len(series)]
        finite = np.concatenate([y[np.isfinite(y)] for y in ys] + [np.zeros(1) if key == "stepping" else np.zeros(0)])
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        chart = charts.Chart(x, charts.Axis(_UNITS[key], *charts.padded(lo, hi)), *STATIC_SIZE)
        path = f"{prefix}charts/{key}"
        chart.log(rec, path)
        for k, ((sname, color), y) in enumerate(zip(series, ys)):
            ok = np.isfinite(y)  # the first series on top (the drum's speed over its command)
            rec.log(f"{path}/{sname}", rr.LineStrips2D([chart.points(t[ok], y[ok])], colors=[color], radii=0.003,
                                                       labels=[sname], show_labels=False, draw_order=19 - k),
                    static=True)
        if key == "stepping":
            rec.log(f"{path}/zero", rr.LineStrips2D([chart.points([x.lo, x.hi], [0.0, 0.0])], colors=[RED],
                                                    radii=0.002, draw_order=14), static=True)


def log_simulation(rec, twin, model, traj, metrics: Metrics, windows: Windows, prefix: str, timeline: str,
                    rest_at: tuple[str, int] | None = None, units: Mapping[str, str] | None = None,
                    static_charts: bool = False) -> None:
    """Scene, plots, report and status of a run (`model`: twin's MJCF compiled for the run;
    `rest_at`: see scene.log_scene; `units`: the design variables' units, see files._unit;
    `static_charts`: the run's charts also as static 2D charts under `charts/`, for
    `best_design_views`)."""
    notes = log_scene(rec, model, twin.contract, traj, prefix, timeline, rest_at)
    control = twin.contract.control
    _log_plots(rec, traj, windows, prefix, timeline, {e.name: e.kind for e in twin.contract.elements},
               control.law if control is not None else None)
    if static_charts:
        _log_static_charts(rec, traj, prefix)
    rec.log(f"{prefix}report", rr.TextDocument(_simulation_report(twin, traj, metrics, windows, notes, units),
                                               media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log(f"{prefix}status", rr.TextLog("ok" if traj.ok else f"DIVERGED: {traj.message}",
                                          level="INFO" if traj.ok else "ERROR"), static=True)


def record_simulation(path: str | Path, twin, traj, metrics: Metrics | None = None,
                      windows: Windows | None = None, spawn: bool = False,
                      units: Mapping[str, str] | None = None) -> Path:
    """Write one simulated run as a rerun recording (.rrd) and return its path.

    Args:
        path: the .rrd file to write (checked before any work; written atomically).
        twin: the `twin.model.twin_model.TwinModel` the run came from; the 3D scene is built from its MJCF
            compiled with the run's design and machine.
        traj: the `twin.core.trajectory.Trajectory`.
        metrics: its `twin.core.metrics.Metrics` (computed from traj and windows when None).
        windows: the transient/steady `Windows` (default: the run's, `Windows.for_profile`), marked on the displacement plot.
        spawn: open the finished file in the rerun viewer.
        units: optional design variable name -> unit for the report (default twin.core.design.UNITS
            for the paper's names, else none).

    Entities (timeline `sim_time`, s, which the recording opens on): `world/...` the body tree
    of the MJCF (cabinet, tub moving with x, z; drum turning, unbalance marked; the 3D view's eye
    framed on the machine's extent), `world/suspension/<element>` lines between live anchor
    points coloured by tension (the force in N as label, not drawn); `plots/displacement/{x,z,radial}` (mm),
    `plots/displacement/{transient,steady}_window`, `plots/spin/{rpm,command}`,
    `plots/force/{f_hor,f_ver}` (N, f_ver downward +), `plots/stepping/margin` (N),
    `plots/tension/<element>` (N), for semi-active dampers `plots/control/<damper>_{u,s}`,
    `plots/damping/<damper>` (N s/m) and `plots/power/<damper>` (W); with feet declared
    `plots/criteria/{translational_margin_N, rotational_margin_Nm, lift_margin_N}`; on a free cabinet
    `plots/cabinet/{slide,yaw}` (mm, deg), `plots/feet/<foot>` (normal force, N) and
    `above/{path,footprint}` (mm, seen from above); `report` (markdown: design, machine, profile, windows, metrics;
    a diverged run says DIVERGED), `status` (text log).
    """
    p = check_path(path, "recording")
    windows = windows or Windows.for_profile(traj.profile)  # the library's default windows
    metrics = metrics if metrics is not None else compute_metrics(traj, windows)
    values = " ".join(f"{k}={v:g}" for k, v in list(values_of(traj.design).items())[:3])
    label = f"simulation {values}" + ("" if traj.ok else " DIVERGED")
    model = twin.compile(traj.design, traj.machine)
    with RrdFile(p, "recording", simulation_views(model, controlled=bool(traj.control), contract=twin.contract,
                                                  traj=traj), SIM_TIMELINE, label) as rec:
        log_simulation(rec, twin, model, traj, metrics, windows, "", SIM_TIMELINE, units=units)
    if spawn:
        open_viewer(p)
    return p
