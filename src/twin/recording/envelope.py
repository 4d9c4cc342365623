"""The safe-speed envelope (twin.studies.envelope) as a recording of static charts: margin and tub
excursion over the top speed (one line per unbalance mass), and the heat map of mass x speed
with its axes and colour bar."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.recording import charts
from twin.recording.files import GREY, RrdFile, check_path, open_viewer
from twin.recording.optimization import viridis_colors
from twin.recording.scene import diverging_colors

ENVELOPE_TIMELINE = "top_speed_rpm"  # the numbers behind the charts (the charts themselves are static)
CELL = 16  # heat map pixels per grid cell


def _mass_shade(masses: np.ndarray, values) -> np.ndarray:
    """RGBA of unbalance masses: viridis from the lightest (dark) to the heaviest (yellow)."""
    lo, hi = float(masses.min()), float(masses.max())
    return viridis_colors(1.0 + (np.asarray(values, float) - lo) / (hi - lo if hi > lo else 1.0), 1.0, 2.0)


def _rpm_axis(rpms: np.ndarray) -> charts.Axis:
    lo, hi = charts.padded(float(rpms.min()), float(rpms.max()), 0.03)
    return charts.Axis("top speed [rpm]", lo, hi)


def envelope_layout() -> rrb.Container:
    """Curves left, heat map and safe speeds right."""
    return rrb.Horizontal(
        rrb.Vertical(rrb.Spatial2DView(origin="/envelope/margin", name="Stepping margin [N] over the top speed, one line per unbalance",
                                       visual_bounds=charts.bounds()),
                     rrb.Spatial2DView(origin="/envelope/excursion", name="Largest tub excursion [mm] over the top speed; clearance grey",
                                       visual_bounds=charts.bounds())),
        rrb.Vertical(rrb.Spatial2DView(origin="/envelope/heatmap", name="Margin over unbalance x top speed; unsafe darkened",
                                       visual_bounds=charts.bounds()),
                     rrb.TextDocumentView(origin="/report", name="Safe speeds")))


def log_envelope(rec, masses, rpms, margin, excursion, safe, clearance_mm: float) -> None:
    """Every chart of an envelope, static (NaN cells: not computed yet, for a live view)."""
    masses, rpms = np.asarray(masses, float), np.asarray(rpms, float)
    colors = [tuple(int(c) for c in row[:3]) for row in _mass_shade(masses, masses)]
    x = _rpm_axis(rpms)
    for entity, grid, unit, extra in (("envelope/margin", margin, "N", None),
                                      ("envelope/excursion", excursion, "mm", clearance_mm)):
        finite = grid[np.isfinite(grid)]
        lo = float(finite.min()) if finite.size else 0.0
        hi = float(finite.max()) if finite.size else 1.0
        if extra is not None:
            lo, hi = min(lo, 0.0), max(hi, extra)
        else:
            lo, hi = min(lo, 0.0), max(hi, 0.0)  # 0 N, where the cabinet steps, always in view
        chart = charts.Chart(x, charts.Axis(f"[{unit}]", *charts.padded(lo, hi)))
        chart.log(rec, entity)
        strips, names = [], []
        for i, m in enumerate(masses):
            ok = np.isfinite(grid[i])
            strips.append(chart.points(rpms[ok], grid[i][ok]))
            names.append(f"{m:g} kg")
        rec.log(f"{entity}/lines", rr.LineStrips2D(strips, colors=colors, radii=0.004, labels=names,
                                                   show_labels=False, draw_order=15), static=True)
        pts = np.concatenate(strips) if strips else np.zeros((0, 2))
        cols = np.concatenate([np.tile(c, (len(s), 1)) for c, s in zip(colors, strips)]) if strips else None
        rec.log(f"{entity}/points", rr.Points2D(pts, radii=0.008, colors=cols, draw_order=16), static=True)
        if len(masses) > 1:
            charts.colorbar(rec, f"{entity}/legend", chart, lambda v: _mass_shade(masses, v), float(masses.min()),
                            float(masses.max()), "unbalance [kg]")
        level = 0.0 if extra is None else extra
        rec.log(f"{entity}/level", rr.LineStrips2D([chart.points([x.lo, x.hi], [level, level])], colors=[GREY],
                                                   radii=0.003, draw_order=14,
                                                   labels=["0 N: the cabinet steps" if extra is None else
                                                           f"clearance {extra:g} mm"], show_labels=False),
                static=True)
    # Heat map: one pixel block per grid cell, heaviest mass on top; axes at the cell centres.
    n_m, n_r = len(masses), len(rpms)
    chart = charts.Chart(charts.Axis("top speed [rpm]", -0.5, n_r - 0.5, ticks=range(n_r),
                                     labels=[f"{r:g}" for r in rpms]),
                         charts.Axis("unbalance [kg]", -0.5, n_m - 0.5, ticks=range(n_m),
                                     labels=[f"{m:g}" for m in masses]), width=1.6, height=1.0)
    chart.log(rec, "envelope/heatmap", grid=False)
    finite = margin[np.isfinite(margin)]
    scale = float(np.max(np.abs(finite))) if finite.size and np.max(np.abs(finite)) > 0 else 1.0
    rgba = diverging_colors(-margin[::-1], scale)  # holding (margin > 0) blue, stepping red
    rgba[..., :3] = np.where(safe[::-1, :, None], rgba[..., :3], rgba[..., :3] * 0.45)
    rgba[~np.isfinite(margin[::-1])] = (235, 235, 235, 255)  # not computed (yet)
    image = np.repeat(np.repeat(rgba[..., :3], CELL, axis=0), CELL, axis=1).astype(np.uint8)
    rec.log("envelope/heatmap/cells", rr.Transform3D(scale=[chart.width / (n_r * CELL), chart.height / (n_m * CELL), 1.0]),
            static=True)
    rec.log("envelope/heatmap/cells", rr.Image(image, draw_order=5), static=True)
    charts.colorbar(rec, "envelope/heatmap/legend", chart, lambda v: diverging_colors(-np.asarray(v), scale), -scale, scale,
                    "margin [N]", extra=[("unsafe: darkened", (110, 110, 110, 255))])


def record_envelope(path: str | Path, env, spawn: bool = False) -> Path:
    """Write a twin.studies.envelope.Envelope as a recording (static charts); return its path.

    Entities: `envelope/margin` and `envelope/excursion` (charts over the top speed, rpm: one line
    per unbalance mass, N and mm, with 0 N and the clearance), `envelope/heatmap` (the margin of
    every cell: rows the unbalance masses, heaviest on top, columns the speeds; blue holds, red
    steps, unsafe cells darkened; axes and a colour bar in N), `report` (the highest safe speed per
    mass and the definitions), and the numbers behind the charts on the `top_speed_rpm` timeline:
    `envelope/data/{margin_N,excursion_mm}` (one series per mass).
    """
    check = check_path(path, "recording")
    masses, rpms = np.asarray(env.masses_kg), np.asarray(env.rpms)
    with RrdFile(check, "recording", envelope_layout(), ENVELOPE_TIMELINE,
              f"safe-speed envelope, {len(masses)} x {len(rpms)}") as rec:
        log_envelope(rec, masses, rpms, env.margin_N, env.excursion_mm, env.safe, env.clearance_mm)
        # The numbers behind the charts, to read back (RecordingReader.series), one series per mass.
        speed = [rr.TimeColumn(ENVELOPE_TIMELINE, sequence=np.round(rpms).astype(np.int64))]
        for entity, grid in (("envelope/data/margin_N", env.margin_N), ("envelope/data/excursion_mm", env.excursion_mm)):
            rec.log(entity, rr.SeriesLines(names=[f"{m:g} kg" for m in masses]), static=True)
            rec.send_columns(entity, indexes=speed, columns=rr.Scalars.columns(scalars=np.asarray(grid, float).T))
        rows = ["| unbalance (kg) | highest safe speed (rpm) | unsafe below it (rpm) |", "|---|---|---|"]
        rows += [f"| {mu:g} | {'none' if top is None else f'{top:.0f}'} | {', '.join(f'{r:.0f}' for r in gaps)} |"
                 for mu, top, gaps in zip(masses, env.max_safe_rpm, env.unsafe_below_rpm)]
        text = ["# Safe-speed envelope", "", "Design: " + ", ".join(f"{k} = {v:.6g}" for k, v in env.design.items()),
                "", *rows, "", f"Clearance {env.clearance_mm:g} mm ({env.clearance_source}). A point is safe when its "
                "run is ok, the stepping criterion holds (on feet: the cabinet did not walk) and the tub's largest "
                "excursion stays within the clearance; the highest safe speed is the largest grid speed whose run (a "
                "whole spin-up to it) is safe. Heat map: rows are the masses (heaviest on top), columns the speeds; blue "
                "holds, red steps, unsafe points darkened."]
        rec.log("report", rr.TextDocument("\n".join(text), media_type=rr.MediaType.MARKDOWN), static=True)
    if spawn:
        open_viewer(check)
    return check
