"""Static charts drawn in rerun's 2D views: a framed plot area with ticks, tick labels and axis
titles in the data's units, and colour bars.

Rerun's 2D views have no axes of their own, and its time-series views read on one timeline at a
time; what has no time axis (a population plane, a heat map of speed against mass, a curve over
rpm) is drawn here. Every chart is a box of `Chart.width` x `Chart.height` scene units, the
data's range mapped into it (larger values up: 2D views point y down). `Chart.bounds` is the
visual range that frames the box with its labels.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

INK = (60, 60, 60, 255)  # frame, ticks and labels
GRID = (215, 215, 215, 255)
TICK = 0.025  # tick length, scene units


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About n round values or more (steps of 1, 2 or 5 times a power of ten) inside [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    raw = (hi - lo) / max(n - 1, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 5.0, 10.0) if m * mag >= raw * 0.75)
    first = math.ceil(lo / step - 1e-9) * step
    ticks = [first + i * step for i in range(int((hi - first) / step + 1e-9) + 1)]
    return [0.0 if abs(t) < step * 1e-9 else t for t in ticks]


def fmt_tick(v: float) -> str:
    """A tick value without trailing noise: 0.075, 6000, 12000."""
    return f"{v:.6g}"


@dataclasses.dataclass(frozen=True)
class Axis:
    """One axis: its title (with the unit), the range shown, and the tick values with their labels
    (default: round values of the range)."""

    title: str
    lo: float
    hi: float
    ticks: tuple[float, ...] | None = None
    labels: tuple[str, ...] | None = None

    def __post_init__(self):
        lo, hi = float(self.lo), float(self.hi)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            lo, hi = 0.0, 1.0
        if hi <= lo:  # no spread: a unit span around the value
            lo, hi = lo - 0.5, lo + 0.5
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        ticks = tuple(nice_ticks(lo, hi)) if self.ticks is None else tuple(float(t) for t in self.ticks)
        object.__setattr__(self, "ticks", ticks)
        labels = tuple(fmt_tick(t) for t in ticks) if self.labels is None else tuple(self.labels)
        if len(labels) != len(ticks):
            raise ValueError(f"axis {self.title!r}: {len(labels)} labels for {len(ticks)} ticks")
        object.__setattr__(self, "labels", labels)

    def unit(self, v) -> np.ndarray:
        """Values as the share [0, 1] of the range."""
        return (np.asarray(v, float) - self.lo) / (self.hi - self.lo)


def padded(lo: float, hi: float, share: float = 0.05) -> tuple[float, float]:
    """A range widened by `share` of its span on both sides, so points on its edges show whole."""
    span = (hi - lo) if hi > lo else 1.0
    return lo - share * span, hi + share * span


def bounds(width: float = 1.6, height: float = 1.0) -> rrb.VisualBounds2D:
    """The visual range of a chart's box with room for its tick labels, titles and a colour bar on
    the right (a 2D view's blueprint needs it before the chart is drawn)."""
    w, h = width, height
    return rrb.VisualBounds2D(x_range=[-0.3 * h, w + 0.42 * h], y_range=[-0.2 * h, h + 0.36 * h])


def readable_range(lo: float, hi: float, max_steps: int = 6, edge: float = 0.05) -> tuple[float, float] | None:
    """A time-series chart's y range on which rerun's chart labels at least two values, or None
    where its own range does. Its charts label grid lines only at powers of ten, and only those
    far enough apart on screen: 0-900 rpm in a short chart has 100 rpm lines too close to label
    and one 1000 rpm line out of range (only "0" shows), and a tub moving +-8 mm gets one
    labelled 10 mm line, at 0. The range is then widened on its cheaper side to the next
    multiple of the labelled step (0-1000 rpm, -8 to 10 mm), and `edge` of the step beyond."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return None
    step = 10.0 ** math.floor(math.log10(hi - lo))
    if (hi - lo) / step > max_steps:
        step *= 10.0
    a, b = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)  # the labelled multiples inside
    if b - a + 1 >= 2:
        return None
    new_lo, new_hi = lo, hi
    while b - a + 1 < 2:  # one more multiple, on the side where it costs less range
        down, up = (a - 1) * step, (b + 1) * step
        if lo - down < up - hi:
            a, new_lo = a - 1, down
        else:
            b, new_hi = b + 1, up
    # A margin of a twentieth of the step: a label on the range's very edge is not drawn.
    return new_lo - edge * step, new_hi + edge * step


def y_axis(*values) -> rrb.ScalarAxis | None:
    """The y axis of a time-series view over these values (NaN ignored), see `readable_range`;
    None leaves the viewer's own."""
    v = np.concatenate([np.ravel(np.asarray(a, float)) for a in values]) if values else np.zeros(0)
    v = v[np.isfinite(v)]
    rng = readable_range(float(v.min()), float(v.max())) if v.size else None
    return rrb.ScalarAxis(range=rng) if rng is not None else None


@dataclasses.dataclass(frozen=True)
class Chart:
    """A plot area: x and y axes drawn into a box of width x height scene units."""

    x: Axis
    y: Axis
    width: float = 1.6
    height: float = 1.0

    def points(self, xs, ys) -> np.ndarray:
        """Data values (n,) and (n,) as scene positions (n, 2)."""
        return np.stack([self.x.unit(xs) * self.width, (1.0 - self.y.unit(ys)) * self.height], axis=-1)

    @property
    def bounds(self) -> rrb.VisualBounds2D:
        return bounds(self.width, self.height)

    def log(self, rec, path: str, grid: bool = True) -> None:
        """The frame, grid lines, ticks, tick labels and axis titles (static, under `path`)."""
        w, h = self.width, self.height
        rec.log(f"{path}/frame", rr.LineStrips2D([[[0, 0], [w, 0], [w, h], [0, h], [0, 0]]], colors=[INK],
                                                  radii=0.003, draw_order=20), static=True)
        xs = self.x.unit(self.x.ticks) * w
        ys = (1.0 - self.y.unit(self.y.ticks)) * h
        if grid:
            lines = [[[x, 0], [x, h]] for x in xs] + [[[0, y], [w, y]] for y in ys]
            rec.log(f"{path}/grid", rr.LineStrips2D(lines, colors=[GRID], radii=0.0015, draw_order=1), static=True)
        ticks = [[[x, h], [x, h + TICK]] for x in xs] + [[[-TICK, y], [0, y]] for y in ys]
        rec.log(f"{path}/ticks", rr.LineStrips2D(ticks, colors=[INK], radii=0.003, draw_order=20), static=True)
        # Labels are drawn centred below a point: x labels under their tick, y labels left of theirs.
        text(rec, f"{path}/x_labels", np.stack([xs, np.full(len(xs), h + 1.6 * TICK)], axis=1), self.x.labels)
        text(rec, f"{path}/y_labels", np.stack([np.full(len(ys), -0.13 * h), ys - 0.035 * h], axis=1),
              self.y.labels)
        text(rec, f"{path}/x_title", [[w / 2, h + 0.17 * h]], [self.x.title])
        text(rec, f"{path}/y_title", [[0.0, -0.12 * h]], [self.y.title])


def text(rec, path: str, positions, labels: Sequence[str]) -> None:
    """Labels at scene positions (static), drawn by invisibly small points: rerun centres each
    label just below its point."""
    positions = np.asarray(positions, float).reshape(-1, 2)
    rec.log(path, rr.Points2D(positions, radii=1e-4, colors=[INK], labels=list(labels), show_labels=True,
                              draw_order=30), static=True)


def colorbar(rec, path: str, chart: Chart, colors: Callable[[np.ndarray], np.ndarray], lo: float, hi: float,
             title: str, extra: Sequence[tuple[str, tuple]] = ()) -> None:
    """A vertical colour bar right of the chart's box: `colors(values)` gives RGBA rows, lo at the
    bottom, hi on top, labelled with round values; `extra` adds swatches below it (name, RGBA)."""
    w, h = chart.width, chart.height
    x0, x1 = w + 0.08 * h, w + 0.14 * h
    n = 48
    edges = np.linspace(h, 0.0, n + 1)  # bottom (lo) to top (hi)
    values = lo + (np.arange(n) + 0.5) / n * (hi - lo)
    xm, half = (x0 + x1) / 2, (x1 - x0) / 2
    rec.log(f"{path}/bar", rr.Boxes2D(centers=[[xm, (a + b) / 2] for a, b in zip(edges[:-1], edges[1:])],
                                      half_sizes=[[half, (a - b) / 2] for a, b in zip(edges[:-1], edges[1:])],
                                      colors=colors(values), radii=0.0, draw_order=10), static=True)
    # Boxes2D draw outlines: fill the bar with one thick line per step as well.
    strips = [[[xm, a], [xm, b]] for a, b in zip(edges[:-1], edges[1:])]
    rec.log(f"{path}/fill", rr.LineStrips2D(strips, colors=colors(values), radii=half, draw_order=11), static=True)
    span = hi - lo if hi > lo else 1.0
    ticks = [t for t in nice_ticks(lo, hi, 4)] if hi > lo else [lo]
    ys = [h - (t - lo) / span * h for t in ticks]
    text(rec, f"{path}/labels", [[x1 + 0.1 * h, y - 0.035 * h] for y in ys], [fmt_tick(t) for t in ticks])
    text(rec, f"{path}/title", [[xm + 0.05 * h, -0.12 * h]], [title])
    for i, (name, rgba) in enumerate(extra):
        y = h + (0.1 + 0.09 * i) * h
        rec.log(f"{path}/swatch_{i}", rr.Points2D([[xm, y]], radii=0.02 * h, colors=[rgba], labels=[name],
                                                  show_labels=True, draw_order=30), static=True)
