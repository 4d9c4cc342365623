"""Measurement recordings: accelerometer signals, the estimated motion and what to compare it with."""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.core.errors import InputError
from twin.recording import charts
from twin.recording.files import MEAS_TIMELINE, RrdFile, check_path, log_series, md_table, open_viewer
from twin.recording.palette import HIDDEN_LEGEND


def _vector(a, n: int | None, what: str, finite: bool = False) -> np.ndarray:
    v = np.asarray(a, float)
    if v.ndim != 1 or (n is not None and len(v) != n):
        raise InputError(f"{what} must be a 1-D array of {n if n is not None else 'n'} samples, got shape {v.shape}")
    if finite and not np.all(np.isfinite(v)):
        raise InputError(f"{what} has non-finite values")
    return v


def _check_times(t, what: str) -> np.ndarray:
    t = _vector(t, None, what, finite=True)
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise InputError(f"{what} must hold at least 2 strictly increasing times")
    return t


def _check_reference(ref, what: str) -> dict | None:
    if ref is None:
        return None
    if not isinstance(ref, Mapping) or "t" not in ref:
        raise InputError(f"{what} must be a dict with key t and any of x, z, rpm")
    unknown = sorted(set(ref) - {"t", "x", "z", "rpm"})
    if unknown:
        raise InputError(f"{what} has unknown keys {', '.join(unknown)}; expected t, x, z, rpm")
    t = _check_times(ref["t"], f"{what}['t']")
    out = {"t": t}
    for k in ("x", "z", "rpm"):
        if ref.get(k) is not None:
            out[k] = _vector(ref[k], len(t), f"{what}[{k!r}]")
    if len(out) == 1:
        raise InputError(f"{what} needs at least one of x, z, rpm")
    return out


def _rms_against(t, est, ref_t, ref_v) -> float:
    """RMS of est - ref over the samples where both exist (ref interpolated onto t inside its span)."""
    inside = (t >= ref_t[0]) & (t <= ref_t[-1])
    r = np.interp(t[inside], ref_t, ref_v)
    d = est[inside] - r
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d * d))) if d.size else float("nan")


REF_COLORS = {"estimate": (220, 60, 40), "truth": (40, 40, 40), "twin": (40, 110, 220)}
REF_NAMES = {"estimate": "red", "truth": "black", "twin": "blue"}
# More references (validate's twin through the chain and its exact motion) in hues far from the
# estimate's red and from each other.
MORE_COLORS = [((0, 150, 110), "green"), ((140, 50, 190), "purple"), ((230, 150, 0), "orange"),
               ((20, 150, 200), "sky blue")]


def _slug(name: str) -> str:
    return re.sub(r"[^0-9A-Za-z]+", "_", name).strip("_").lower() or "reference"


def record_measurement(path: str | Path, t, acc_raw, acc_filtered, x_est, z_est, rpm_est,
                       truth: Mapping | None = None, twin_prediction: Mapping | None = None,
                       spawn: bool = False, references: Mapping[str, Mapping] | None = None) -> Path:
    """Write an accelerometer estimate (and what to compare it with) as a rerun recording (.rrd).

    Args:
        path: the .rrd file to write (checked before any work; written atomically).
        t: sample times (n,) in s, finite, strictly increasing.
        acc_raw, acc_filtered: accelerometer (n, 3) in m/s^2 (x, y, z), as measured and filtered.
        x_est, z_est: estimated tub displacement (n,) in m (NaN allowed where there is none).
        rpm_est: estimated drum speed (n,) in rpm, NaN where the estimate is invalid.
        truth, twin_prediction: optional dicts with key `t` (their own times, s) and any of
            `x`, `z` (m) and `rpm`, each the length of their `t`: the true motion (synthetic data)
            and the twin's simulated prediction, drawn beside the estimate.
        spawn: open the finished file in the rerun viewer.
        references: more traces of the same form by name (e.g. the twin's accelerometer put
            through the same chain), drawn and compared like truth and twin.

    Entities (timeline `time`, s, which the recording opens on): `acc/{x,y,z}/{raw,filtered}`
    (m/s^2), `displacement/{x,z}/{estimate,truth,twin,<reference>}` (mm, a reference's name in
    lower case with `_` for anything but letters and digits), `spin/{estimate,truth,twin,<reference>}`
    (rpm), `report` (sample counts and RMS errors of the estimate against each reference).
    """
    t = _check_times(t, "t")
    n = len(t)
    acc = {}
    for name, a in (("acc_raw", acc_raw), ("acc_filtered", acc_filtered)):
        a = np.asarray(a, float)
        if a.shape != (n, 3):
            raise InputError(f"{name} must have shape ({n}, 3) (m/s^2, x y z), got {a.shape}")
        acc[name] = a
    est = {"x": _vector(x_est, n, "x_est"), "z": _vector(z_est, n, "z_est"), "rpm": _vector(rpm_est, n, "rpm_est")}
    refs = {"truth": _check_reference(truth, "truth"), "twin": _check_reference(twin_prediction, "twin_prediction")}
    ref_colors, colour_names = dict(REF_COLORS), dict(REF_NAMES)
    for i, (name, ref) in enumerate((references or {}).items()):
        key = _slug(str(name))
        if key in refs or key == "estimate":
            raise InputError(f"references: {name!r} names a trace twice (estimate, truth and twin are taken)")
        refs[key] = _check_reference(ref, f"references[{name!r}]")
        ref_colors[key], colour_names[key] = MORE_COLORS[i % len(MORE_COLORS)]
    names = {"truth": "truth", "twin": "twin"} | {_slug(str(k)): str(k) for k in references or {}}
    check = check_path(path, "recording")
    tl = MEAS_TIMELINE
    display = {"x": 1e3, "z": 1e3, "rpm": 1.0}

    def shown(q):  # every trace of a quantity in its display unit, for a y range the viewer labels
        return [est[q] * display[q]] + [r[q] * display[q] for r in refs.values() if r is not None and q in r]

    def key(q):  # the title's colour key (the legend box, which rerun draws over the data, is hidden)
        return ", ".join(f"{'estimate' if k == 'estimate' else names[k]} {colour_names[k]}"
                         for k in ("estimate", *refs) if k == "estimate" or (refs[k] is not None and q in refs[k]))

    hidden = HIDDEN_LEGEND
    acc_views = [rrb.TimeSeriesView(origin=f"/acc/{ax}", name=f"Acceleration {ax} [m/s²]: raw grey, filtered red",
                                    axis_y=charts.y_axis(acc["acc_raw"][:, "xyz".index(ax)]), plot_legend=hidden)
                 for ax in "xzy"]
    est_views = [rrb.TimeSeriesView(origin="/displacement/x", name=f"Displacement x [mm]: {key('x')}",
                                    axis_y=charts.y_axis(*shown("x")), plot_legend=hidden),
                 rrb.TimeSeriesView(origin="/displacement/z", name=f"Displacement z [mm]: {key('z')}",
                                    axis_y=charts.y_axis(*shown("z")), plot_legend=hidden),
                 rrb.TimeSeriesView(origin="/spin", name=f"Drum speed [rpm]: {key('rpm')}",
                                    axis_y=charts.y_axis(*shown("rpm")), plot_legend=hidden)]
    layout = rrb.Horizontal(rrb.Vertical(*acc_views, rrb.TextDocumentView(origin="/report", name="Report")),
                            rrb.Vertical(*est_views), column_shares=[1, 1])
    with RrdFile(check, "recording", layout, tl, f"measurement, {n} samples") as rec:
        for j, ax in enumerate("xyz"):
            log_series(rec, f"acc/{ax}/raw", t, acc["acc_raw"][:, j], f"a{ax} raw", [(170, 170, 170)], tl, width=1.0)
            log_series(rec, f"acc/{ax}/filtered", t, acc["acc_filtered"][:, j], f"a{ax} filtered", [(220, 60, 40)], tl)
        rows = {"samples": n, "duration [s]": float(t[-1] - t[0]),
                "sample rate [Hz]": float((n - 1) / (t[-1] - t[0])),
                "valid rpm estimates": int(np.isfinite(est["rpm"]).sum())}
        for q, scale, unit, base in (("x", 1e3, "mm", "displacement/x"), ("z", 1e3, "mm", "displacement/z"),
                                     ("rpm", 1.0, "rpm", "spin")):
            log_series(rec, f"{base}/estimate", t, est[q] * scale, f"{q} estimate [{unit}]", [ref_colors["estimate"]], tl)
            for rname, ref in refs.items():
                if ref is not None and q in ref:
                    log_series(rec, f"{base}/{rname}", ref["t"], ref[q] * scale, f"{q} {names[rname]} [{unit}]",
                            [ref_colors[rname]], tl, width=1.0)
                    rows[f"RMS {q} estimate - {names[rname]} [{unit}]"] = \
                        _rms_against(t, est[q], ref["t"], ref[q]) * scale
        legend = [f"{'twin prediction' if k == 'twin' else names[k]} {colour_names[k]}" for k, r in refs.items()
                  if r is not None]
        report = ["# Measurement: estimate from the accelerometer", "", md_table(rows), "",
                  "Raw acceleration grey, filtered red; estimates red" + "".join(f", {x}" for x in legend) + ". "
                  "RMS errors use the reference interpolated onto the measurement times, where both are valid."]
        rec.log("report", rr.TextDocument("\n".join(report), media_type=rr.MediaType.MARKDOWN), static=True)
    if spawn:
        open_viewer(check)
    return check
