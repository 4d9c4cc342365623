"""Simulation recordings: the 3D scene, the time series and the report of one run."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.core.metrics import METRIC_KEYS, Metrics, Windows, compute_metrics, stepping_margin
from twin.core.profiles import RPM
from twin.recording import charts
from twin.recording.files import (GREY, RED, SIM_TIMELINE, _label, _Rrd, _series, _table, _values, check_path,
                                  open_viewer)
from twin.recording.scene import _log_scene, eye


def _window_level(t, y_mm, window, closed: bool) -> float:
    a, b = window
    m = (t >= a - 1e-9) & ((t <= b + 1e-9) if closed else (t < b - 1e-9))
    v = y_mm[m][np.isfinite(y_mm[m])]
    return float(np.max(np.abs(v))) if v.size and np.max(np.abs(v)) > 0 else 1.0


def _log_plots(rec, traj, windows: Windows, prefix: str, timeline: str) -> None:
    t = traj.t

    def line(path, values, names_, color, width=1.5, times=t):
        colors = [color] * (len(names_) if isinstance(names_, list) else 1)
        _series(rec, f"{prefix}plots/{path}", times, values, names_, colors, timeline, width)

    x_mm, z_mm = traj.x * 1e3, traj.z * 1e3
    radial_mm = np.hypot(traj.x, traj.z) * 1e3
    line("displacement/x", x_mm, "x [mm]", (220, 60, 40))
    line("displacement/z", z_mm, "z [mm]", (40, 110, 220))
    line("displacement/radial", radial_mm, "radial sqrt(x²+z²) [mm]", (90, 90, 90))
    # Windows: a bracket (top and bottom line) over each window's time span at its largest excursion.
    t_end = float(t[-1])
    for wname, win, closed, color in (("transient", windows.transient, False, (230, 150, 0)),
                                      ("steady", windows.steady, True, (0, 160, 90))):
        a, b = float(win[0]), min(float(win[1]), t_end)
        level = _window_level(t, radial_mm, win, closed)
        line(f"displacement/{wname}_window", [[level, -level], [level, -level]],
             [f"{wname} window {a:g}-{b:g} s"] * 2, color, width=3.0, times=[a, b])
    line("spin/rpm", traj.spin / RPM, "drum speed [rpm]", (40, 110, 220))
    line("spin/command", traj.spin_command / RPM, "command [rpm]", (150, 150, 150), width=1.0)
    line("force/f_hor", traj.f_hor, "f_hor [N]", (220, 60, 40))
    line("force/f_ver", traj.f_ver, "f_ver (down +) [N]", (40, 110, 220))
    margin = stepping_margin(traj.f_hor, traj.f_ver, traj.machine.machine_mass_kg, traj.machine.friction)
    line("stepping/margin", margin, "stepping margin [N]", (120, 60, 160))
    line("stepping/zero", [0.0, 0.0], "0 = cabinet steps", RED, width=1.0, times=[float(t[0]), t_end])
    colors = [(40, 160, 60), (120, 200, 80), (200, 120, 20), (240, 170, 60), (20, 110, 40), (80, 150, 50),
              (150, 80, 10), (190, 130, 40)]
    for j, e in enumerate(traj.elements):
        line(f"tension/{e}", traj.tension[:, j], f"{e} [N]", colors[j % len(colors)])


def _simulation_report(twin, traj, metrics: Metrics, windows: Windows, notes: list[str],
                       units: Mapping[str, str] | None) -> str:
    status = "OK" if traj.ok else "DIVERGED"
    out = [f"# Simulation: {status}", ""]
    if not traj.ok:
        out += [f"**DIVERGED**: {traj.message or 'the integration became unstable'}. The metrics are "
                "undefined (NaN) and the plots show the integrator's output, not physics.", ""]
    dt = float(traj.t[1] - traj.t[0]) if len(traj.t) > 1 else float("nan")
    out += [f"Model: `{getattr(twin, 'where', '?')}`, {len(traj.t)} samples every {dt * 1e3:.4g} ms "
            f"({float(traj.t[-1]):.4g} s).", ""]
    out += ["## Design", "", _table({_label(k, units): v for k, v in _values(traj.design).items()}), ""]
    out += ["## Machine", "", _table(traj.machine.as_dict()), ""]
    out += ["## Spin profile", "", _table(traj.profile.as_dict()), ""]
    out += ["## Windows", "", _table({"transient [s]": f"{windows.transient[0]:g} to {windows.transient[1]:g}",
                                      "steady [s]": f"{windows.steady[0]:g} to {windows.steady[1]:g}"}), ""]
    out += ["## Metrics", "", _table({k: getattr(metrics, k) for k in METRIC_KEYS}, ("measure", "value")), ""]
    if notes:
        out += ["3D scene: " + "; ".join(notes) + ".", ""]
    out += ["Colours of the springs and dampers: red pulls, blue pushes, grey is zero "
            "(scale: the largest |tension| of the run)."]
    return "\n".join(out)


def _plot_values(traj) -> dict[str, list[np.ndarray]]:
    """What each chart of a run plots, in its display unit (for readable y ranges)."""
    margin = stepping_margin(traj.f_hor, traj.f_ver, traj.machine.machine_mass_kg, traj.machine.friction)
    return {"displacement": [traj.x * 1e3, traj.z * 1e3, np.hypot(traj.x, traj.z) * 1e3],
            "spin": [traj.spin / RPM, traj.spin_command / RPM], "force": [traj.f_hor, traj.f_ver],
            "stepping": [margin, np.zeros(1)], "tension": [traj.tension]}


def _simulation_views(model, prefix: str = "", name: str = "Simulation", traj=None) -> rrb.Container:
    """The layout of a run: the machine framed in 3D, report and tensions below it, plots right
    (`traj`: the run, whose values give each chart a y range the viewer labels)."""
    p = f"/{prefix}plots"
    values = _plot_values(traj) if traj is not None else {}

    def chart(key: str, title: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=f"{p}/{key}", name=title,
                                  axis_y=charts.y_axis(*values[key]) if key in values else None)

    left = rrb.Vertical(rrb.Spatial3DView(origin=f"/{prefix}world", name="Machine (3D)", eye_controls=eye(model)),
                        rrb.Tabs(rrb.TextDocumentView(origin=f"/{prefix}report", name="Report"),
                                 chart("tension", "Element tension [N]")),
                        row_shares=[3, 2])
    right = rrb.Vertical(chart("displacement", "Tub displacement [mm]"), chart("spin", "Drum speed [rpm]"),
                         chart("force", "Cabinet forces [N]"), chart("stepping", "Stepping margin [N]"))
    return rrb.Horizontal(left, right, column_shares=[1, 1], name=name)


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


def best_design_views(model, prefix: str, name: str) -> rrb.Container:
    """A run's tab whose charts are static (they read on any timeline): the machine in 3D and the
    report left, the charts over the run's time right."""
    left = rrb.Vertical(rrb.Spatial3DView(origin=f"/{prefix}world", name="Machine (3D)", eye_controls=eye(model)),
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


def _log_simulation(rec, twin, model, traj, metrics: Metrics, windows: Windows, prefix: str, timeline: str,
                    rest_at: tuple[str, int] | None = None, units: Mapping[str, str] | None = None,
                    static_charts: bool = False) -> None:
    """Scene, plots, report and status of a run (`model`: twin's MJCF compiled for the run;
    `rest_at`: see scene._log_scene; `units`: the design variables' units, see files._unit;
    `static_charts`: the run's charts also as static 2D charts under `charts/`, for
    `best_design_views`)."""
    notes = _log_scene(rec, model, twin.contract, traj, prefix, timeline, rest_at)
    _log_plots(rec, traj, windows, prefix, timeline)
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
        twin: the `twin.model.TwinModel` the run came from; the 3D scene is built from its MJCF
            compiled with the run's design and machine.
        traj: the `twin.simulation.Trajectory`.
        metrics: its `twin.metrics.Metrics` (computed from traj and windows when None).
        windows: the transient/steady `Windows` (default `Windows()`), marked on the displacement plot.
        spawn: open the finished file in the rerun viewer.
        units: optional design variable name -> unit for the report (default twin.design.UNITS
            for the paper's names, else none).

    Entities (timeline `sim_time`, s, which the recording opens on): `world/...` the body tree
    of the MJCF (cabinet, tub moving with x, z; drum turning, unbalance marked; the 3D view's eye
    framed on the machine's extent), `world/suspension/<element>` lines between live anchor
    points coloured by tension (the force in N as label, not drawn); `plots/displacement/{x,z,radial}` (mm),
    `plots/displacement/{transient,steady}_window`, `plots/spin/{rpm,command}`,
    `plots/force/{f_hor,f_ver}` (N, f_ver downward +), `plots/stepping/margin` (N),
    `plots/tension/<element>` (N); `report` (markdown: design, machine, profile, windows, metrics;
    a diverged run says DIVERGED), `status` (text log).
    """
    p = check_path(path, "recording")
    windows = windows or Windows()
    metrics = metrics if metrics is not None else compute_metrics(traj, windows)
    values = " ".join(f"{k}={v:g}" for k, v in list(_values(traj.design).items())[:3])
    label = f"simulation {values}" + ("" if traj.ok else " DIVERGED")
    model = twin.compile(traj.design, traj.machine)
    with _Rrd(p, "recording", _simulation_views(model, traj=traj), SIM_TIMELINE, label) as rec:
        _log_simulation(rec, twin, model, traj, metrics, windows, "", SIM_TIMELINE, units=units)
    if spawn:
        open_viewer(p)
    return p
