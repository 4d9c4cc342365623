"""The safe-speed envelope (twin.studies.envelope) as a recording on the `top_speed_rpm` timeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.recording.files import GREY, RrdFile, check_path, open_viewer
from twin.recording.optimization import viridis_colors
from twin.recording.scene import diverging_colors

ENVELOPE_TIMELINE = "top_speed_rpm"


def record_envelope(path: str | Path, env, spawn: bool = False) -> Path:
    """Write a twin.envelope.Envelope as a recording on the `top_speed_rpm` timeline; return its path.

    Entities: `envelope/margin` and `envelope/excursion_mm` (one series per unbalance mass over the
    top speed; N, mm, with the clearance), `envelope/heatmap` (an image: rows are the unbalance
    masses, heaviest on top, columns the speeds; blue holds, red steps, unsafe points darkened),
    `report` (the highest safe speed per mass and the definitions).
    """
    check = check_path(path, "recording")
    masses, rpms = np.asarray(env.masses_kg), np.asarray(env.rpms)
    labels = [f"{mu:g} kg" for mu in masses]
    colors = [tuple(int(c) for c in row[:3]) for row in viridis_colors(np.linspace(1.0, 2.0, len(masses)), 1.0, 2.0)]
    tab = f"(timeline: {ENVELOPE_TIMELINE})"
    layout = rrb.Horizontal(
        rrb.Vertical(rrb.TimeSeriesView(origin="/envelope/margin", name=f"Stepping margin [N] vs rpm {tab}"),
                     rrb.TimeSeriesView(origin="/envelope/excursion_mm", name=f"Largest tub excursion [mm] vs rpm {tab}")),
        rrb.Vertical(rrb.Spatial2DView(origin="/envelope/heatmap", name="Margin: mass (rows) x rpm"),
                     rrb.TextDocumentView(origin="/report", name="Safe speeds")))
    speed = [rr.TimeColumn(ENVELOPE_TIMELINE, sequence=np.round(rpms).astype(np.int64))]
    margin, excursion, safe = env.margin_N, env.excursion_mm, env.safe
    with RrdFile(check, "recording", layout, ENVELOPE_TIMELINE, f"safe-speed envelope, {len(masses)} x {len(rpms)}") as rec:
        for entity, grid, extra in (("envelope/margin", margin, None),
                                    ("envelope/excursion_mm", excursion, env.clearance_mm)):
            names_ = labels + ([f"clearance {extra:g} mm"] if extra is not None else [])
            values = grid.T if extra is None else np.column_stack([grid.T, np.full(len(rpms), extra)])
            rec.log(entity, rr.SeriesLines(names=names_, colors=colors + ([GREY[:3]] if extra is not None else []),
                                           widths=[1.5] * len(names_)), static=True)
            rec.send_columns(entity, indexes=speed, columns=rr.Scalars.columns(scalars=values))
        cell = 16
        scale = float(np.nanmax(np.abs(margin))) or 1.0
        rgba = diverging_colors(-margin[::-1], scale)  # holding (margin > 0) blue, stepping red
        rgba[..., :3] = np.where(safe[::-1, :, None], rgba[..., :3], rgba[..., :3] * 0.45)
        image = np.repeat(np.repeat(rgba[..., :3], cell, axis=0), cell, axis=1).astype(np.uint8)
        rec.log("envelope/heatmap", rr.Image(image), static=True)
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
