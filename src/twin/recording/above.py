"""The cabinet on its feet seen from above: true to scale in mm with its axes, its footprint at
rest, the feet's paths magnified so that sub-millimetre walking shows, and the footprint moving on
the timeline (the view *Cabinet from above [mm]* of a free cabinet's recording)."""

from __future__ import annotations

import dataclasses

import numpy as np
import rerun as rr

from twin.recording import charts
from twin.recording.files import duration_column
from twin.recording.palette import FOOT_COLORS, LIGHT_GREY, PURPLE

INK = (40, 40, 40)


def feet_of(traj) -> list[str]:
    """The feet whose positions the run holds (`foot_<name>_pos`), in the run's order."""
    return [k[5:-4] for k in traj.extra if k.startswith("foot_") and k.endswith("_pos")]


@dataclasses.dataclass(frozen=True)
class TopView:
    """The cabinet seen from above (x right, y up the page: towards the rear), true to scale in mm:
    its footprint at rest, and the feet's and the centre's paths magnified `gain` times about their
    place at rest (round 1, 2, 5 x 10^k: the largest path at most 15 % of the footprint's smaller
    side), so that sub-millimetre walking shows; `bar_mm` is the length of the scale bar of the
    paths (what `bar_mm * gain` scene mm stand for)."""

    chart: charts.Chart
    rest_mm: np.ndarray  # (nfoot, 2) the feet at rest
    moved_mm: np.ndarray  # (n, nfoot, 2) each foot's displacement from rest
    gain: float
    bar_mm: float

    @classmethod
    def of(cls, traj, feet) -> TopView:
        pos = np.stack([1e3 * traj.extra[f"foot_{f}_pos"][:, :2] for f in feet], axis=1)  # (n, nfoot, 2) mm
        rest = pos[0]
        moved = pos - rest
        reach = float(np.max(np.hypot(moved[..., 0], moved[..., 1]))) if len(moved) else 0.0
        lo, hi = rest.min(axis=0), rest.max(axis=0)
        side = float(max(min(hi - lo), 1.0))
        gain = 1.0
        if reach > 0:
            want = 0.15 * side / reach
            gain = max(1.0, max((m * 10.0 ** e for e in range(0, 9) for m in (1, 2, 5) if m * 10.0 ** e <= want),
                                default=1.0))
        bar = max((v for v in charts.nice_ticks(0.0, reach, 3) if v > 0), default=reach) if reach > 0 else 0.0
        pad = 0.3 * float(max(hi - lo))  # room for the feet's names and paths round the footprint
        x = charts.Axis("x [mm]", lo[0] - pad, hi[0] + pad)
        y = charts.Axis("y [mm] (towards the rear)", lo[1] - pad, hi[1] + pad)
        height = 1.0
        width = height * (x.hi - x.lo) / (y.hi - y.lo)
        return cls(charts.Chart(x, y, width, height), rest, moved, gain, bar)

    def points(self, xy_mm) -> np.ndarray:
        xy = np.asarray(xy_mm, float)
        return self.chart.points(xy[..., 0].ravel(), xy[..., 1].ravel()).reshape(xy.shape)


def log_above(rec, traj, feet, prefix: str, timeline: str) -> None:
    """Seen from above: axes in mm, the footprint at rest (grey), each foot's path magnified (its
    colour in *Feet normal forces*), the footprint's centre's path (purple), and the footprint
    moving on the timeline (dark, magnified like the paths), with the paths' scale bar."""
    top = TopView.of(traj, feet)
    base = f"{prefix}above"
    top.chart.log(rec, base)
    order = np.argsort(np.arctan2(*(top.rest_mm - top.rest_mm.mean(axis=0)).T[::-1]))
    ring = lambda xy: np.concatenate([xy[order], xy[order[:1]]])  # noqa: E731 - the outline through the feet
    rec.log(f"{base}/rest", rr.LineStrips2D([top.points(ring(top.rest_mm))], colors=[LIGHT_GREY], radii=0.004,
                                            draw_order=12), static=True)
    shown = top.rest_mm + top.gain * top.moved_mm  # (n, nfoot, 2)
    rec.log(f"{base}/path", rr.LineStrips2D([top.points(shown[:, k]) for k in range(len(feet))],
                                            colors=[FOOT_COLORS[k % len(FOOT_COLORS)][0] for k in range(len(feet))],
                                            radii=0.003, labels=list(feet), show_labels=False, draw_order=16),
            static=True)
    rec.log(f"{base}/centre", rr.LineStrips2D([top.points(shown.mean(axis=1))], colors=[PURPLE], radii=0.003,
                                              draw_order=15), static=True)
    # Each foot's name just outside its corner (a label hangs below its point: lower ones further out).
    centre = top.rest_mm.mean(axis=0)
    out = top.rest_mm - centre
    span = top.chart.y.hi - top.chart.y.lo
    where = top.rest_mm + 0.13 * out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9) * span \
        + np.where(out[:, 1:] > 0, 0.05, -0.02) * np.array([0.0, span])
    charts.text(rec, f"{base}/feet", top.points(where), list(feet))
    step = max(1, len(traj.t) // 400)  # the footprint at about 400 moments
    idx = np.arange(0, len(traj.t), step)
    rec.send_columns(f"{base}/footprint", indexes=[duration_column(traj.t[idx], timeline)],
                     columns=rr.LineStrips2D.columns(strips=[[top.points(ring(shown[i]))] for i in idx])
                     .partition([1] * len(idx)))
    rec.log(f"{base}/footprint", rr.LineStrips2D.from_fields(colors=[INK], radii=[0.004], draw_order=17),
            static=True)
    # The scale bar of the magnified paths, inside the footprint above its centre, its length under it.
    if top.bar_mm > 0:
        y0, x0 = centre[1] + 0.22 * span, centre[0] - 0.5 * top.gain * top.bar_mm
        rec.log(f"{base}/scale", rr.LineStrips2D([top.points([[x0, y0], [x0 + top.gain * top.bar_mm, y0]])],
                                                 colors=[INK], radii=0.006, draw_order=18), static=True)
        charts.text(rec, f"{base}/scale_label", top.points([[centre[0], y0 - 0.03 * span]]), [f"{top.bar_mm:g} mm"])


def title(top: TopView) -> str:
    """The view's title: what the paths are magnified by, and what the scale bar stands for."""
    if top.bar_mm <= 0:
        return "Cabinet from above [mm]: the feet did not move"
    paths = f"feet's paths x{top.gain:g}" if top.gain > 1 else "feet's paths to scale"
    return f"Cabinet from above [mm]: {paths}, bar {top.bar_mm:g} mm"
