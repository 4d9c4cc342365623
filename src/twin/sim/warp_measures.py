"""The measures the warp engine takes on the device, and the Metrics made of them on the host.

Each step a kernel (twin.sim.warp_kernels.measure) derives a handful of signals from the sensors
(the tub's travel in its cabinet, the force on the cabinet, the drum's speed and its distance from
the command, the 3D and floor quantities) and updates the reductions planned here: the window
extremes with what the peak refinement needs, sums, last values and the spin-up crossing. A few
dozen floats per world come back, whatever the run's length; from them `metrics` builds what
twin.core.metrics.compute_metrics builds from a whole trajectory, with the statuses of
twin.sim.trajectories and the inputs of twin.sim.checks' half-step check.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from twin.core import names
from twin.core.errors import InputError
from twin.core.metrics import (CRITERIA_KEYS, LIFT_THRESHOLD_MM, MIN_MOTION_M, MIN_WINDOW_SAMPLES, SPIN_UP_FRACTION,
                               WALK_THRESHOLD_MM, Metrics, Windows, no_motion, spin_up_time)
from twin.core.profiles import RPM
from twin.core.units import rpm_of
from twin.model.contract import body_sensors, com_sensor, touch_sensor
from twin.sim import warp_layout as L
from twin.sim.checks import DIVERGED_EXCURSION_M, DIVERGED_SPIN_ERROR, ENVELOPE, SPEED_TOLERANCE

EPS = 1e-9  # compute_metrics' window edges


@dataclasses.dataclass(frozen=True)
class Reduction:
    """One value accumulated over the run: of a signal, over steps start..stop (those a multiple
    of stride), sign +1 for a maximum, -1 for a minimum."""

    name: str
    signal: int
    kind: int
    sign: float = 1.0
    start: int = 0
    stop: int = 0
    stride: int = 1


@dataclasses.dataclass(frozen=True)
class Slots:
    """Where a model's sensors are: the kernel's address table, each group body's (id, com
    acceleration, com pose and rates), each foot's (position, touch), the feet's radii."""

    adr: np.ndarray
    group: np.ndarray
    feet: np.ndarray
    foot_radius: np.ndarray
    feet_names: tuple[str, ...]


def _adr(model: mujoco.MjModel, name: str) -> int:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    return int(model.sensor_adr[i]) if i >= 0 else -1


def slots(twin, model: mujoco.MjModel) -> Slots:
    c = twin.contract
    adr = np.full(L.NADR, -1, np.int32)
    for slot, name in ((L.A_TUB_POS, names.SENSOR_TUB_POS), (L.A_DRUM_SPEED, names.SENSOR_DRUM_SPEED),
                       (L.A_CAB_POS, names.SENSOR_CABINET_POS), (L.A_CAB_QUAT, names.SENSOR_CABINET_QUAT),
                       (L.A_TUB_QUAT, names.SENSOR_TUB_QUAT), (L.A_FRONT, "tub_front_pos"), (L.A_REAR, "tub_rear_pos"),
                       (L.A_CAB_COM, names.SENSOR_CABINET_COM)):
        adr[slot] = _adr(model, name)
    group = np.array([[model.body(b).id, _adr(model, com_sensor(b))] + [_adr(model, s) for s in body_sensors(b).values()]
                      for b in c.group_bodies], np.int32).reshape(-1, 6)
    feet = tuple(f for f in c.feet if _adr(model, f"foot_{f}_pos") >= 0)
    feet_arr = np.array([[_adr(model, f"foot_{f}_pos"), _adr(model, touch_sensor(f))] for f in feet], np.int32).reshape(-1, 2)
    radius = np.array([float(model.geom_size[model.geom(f).id, 0]) for f in feet])
    if c.feet and adr[L.A_CAB_COM] >= 0 and (group[:, 2:] < 0).any():
        raise InputError("the warp engine's 3D stepping criteria need every group body's pose sensors")
    return Slots(adr, group, feet_arr, radius, feet)


def _span(mask: np.ndarray) -> tuple[int, int]:
    idx = np.flatnonzero(mask)
    return (int(idx[0]), int(idx[-1])) if idx.size else (1, 0)


def windows_steps(windows: Windows, nstep: int, dt: float) -> tuple[tuple[int, int], tuple[int, int]]:
    """The transient and steady windows as step ranges (compute_metrics' masks, checked as it checks them)."""
    t = np.arange(nstep) * dt
    tr = (t >= windows.transient[0] - EPS) & (t < windows.transient[1] - EPS)
    st = (t >= windows.steady[0] - EPS) & (t <= windows.steady[1] + EPS)
    if tr.sum() < MIN_WINDOW_SAMPLES or st.sum() < MIN_WINDOW_SAMPLES:
        raise InputError(f"transient and steady windows must each hold at least {MIN_WINDOW_SAMPLES} samples "
                         f"(they hold {int(tr.sum())} and {int(st.sum())} at dt = {t[1] - t[0]:g} s)")
    return _span(tr), _span(st)


def check_reductions(nstep: int, dt: float, stride: int) -> list[Reduction]:
    """twin.sim.checks.check_measures over the samples k = 0, stride, 2 stride, ... (a half-step
    repeat is read at every other step): extremes of x and z over the run and over its last 15 %,
    and the force peaks."""
    t = (np.arange(nstep) * dt)[::stride]
    late = int(np.flatnonzero(t >= 0.85 * t[-1])[0]) * stride
    last = (len(t) - 1) * stride
    out = []
    for sig, name in ((L.S_X, "x"), (L.S_Z, "z")):
        for a, b, part in ((0, last, "run"), (late, last, "late")):
            out += [Reduction(f"check_{name}_{part}_max", sig, L.RED_PEAK, +1, a, b, stride),
                    Reduction(f"check_{name}_{part}_min", sig, L.RED_PEAK, -1, a, b, stride)]
    out += [Reduction("check_fx", L.S_FX, L.RED_PEAK, +1, 0, last, stride),
            Reduction("check_fz", L.S_FZ, L.RED_PEAK, +1, 0, last, stride)]
    return out


def plan(s: Slots, windows: Windows | None, nstep: int, dt: float, stride: int = 1) -> tuple[Reduction, ...]:
    """The reductions of a run: the metrics' (windows None: the step check's alone) and the step check's."""
    last = nstep - 1
    out = [Reduction("excursion", L.S_EXCURSION, L.RED_MAX, +1, 0, last),
           Reduction("spin_error", L.S_SPIN_ERROR, L.RED_MAX, +1, 0, last)]
    out += check_reductions(nstep, dt, stride)
    if windows is None:
        return tuple(out)
    (tr0, tr1), (st0, st1) = windows_steps(windows, nstep, dt)
    for sig, name in ((L.S_X, "x"), (L.S_Z, "z")):
        for a, b, part in ((tr0, tr1, "tr"), (st0, st1, "st")):
            out += [Reduction(f"{name}_{part}_max", sig, L.RED_PEAK, +1, a, b),
                    Reduction(f"{name}_{part}_min", sig, L.RED_PEAK, -1, a, b)]
    out += [Reduction("radial", L.S_RADIAL, L.RED_PEAK, +1, 0, last),
            Reduction("margin", L.S_MARGIN, L.RED_MAX, -1, 0, last),
            Reduction("spin_st", L.S_SPIN, L.RED_SUM, +1, st0, st1),
            Reduction("spinup_step", L.S_ABS_SPIN, L.RED_CROSS_STEP, +1, 0, last),
            Reduction("spinup_before", L.S_ABS_SPIN, L.RED_CROSS_BEFORE, +1, 0, last),
            Reduction("spinup_at", L.S_ABS_SPIN, L.RED_CROSS_AT, +1, 0, last)]
    if s.adr[L.A_TUB_QUAT] >= 0:
        out += [Reduction("rock", L.S_ABS_ROCK, L.RED_MAX, +1, 0, last),
                Reduction("roll", L.S_ABS_ROLL, L.RED_MAX, +1, 0, last),
                Reduction("yaw", L.S_ABS_YAW, L.RED_MAX, +1, 0, last),
                Reduction("tilt", L.S_TILT, L.RED_MAX, +1, 0, last),
                Reduction("rock_st_max", L.S_ROCK, L.RED_MAX, +1, st0, st1),
                Reduction("rock_st_min", L.S_ROCK, L.RED_MAX, -1, st0, st1)]
    for e, end in enumerate(("front", "rear")):
        if s.adr[L.A_FRONT + e] >= 0:
            for sig, axis in ((L.S_FRONT_X + 3 * e, "x"), (L.S_FRONT_Z + 3 * e, "z")):
                out += [Reduction(f"{end}_{axis}_st_max", sig, L.RED_MAX, +1, st0, st1),
                        Reduction(f"{end}_{axis}_st_min", sig, L.RED_MAX, -1, st0, st1)]
            out.append(Reduction(f"{end}_radial", L.S_FRONT_RADIAL + 3 * e, L.RED_MAX, +1, 0, last))
    if len(s.feet) and s.adr[L.A_CAB_COM] >= 0:
        out += [Reduction(k, sig, L.RED_MAX, -1, 0, last) for k, sig in
                zip(CRITERIA_KEYS, (L.S_TRANSLATIONAL, L.S_ROTATIONAL, L.S_LIFT_MARGIN))]
    if s.adr[L.A_CAB_POS] >= 0:
        out += [Reduction("slide", L.S_SLIDE, L.RED_MAX, +1, 0, last),
                Reduction("slide_final", L.S_SLIDE, L.RED_LAST, +1, 0, last),
                Reduction("lift", L.S_LIFT, L.RED_MAX, +1, 0, last)]
        if s.adr[L.A_CAB_QUAT] >= 0:
            out.append(Reduction("cabinet_yaw", L.S_ABS_CAB_YAW, L.RED_MAX, +1, 0, last))
        out += [Reduction(f"touch_{f}", L.S_TOUCH + i, L.RED_MAX, -1, 0, last)
                for i, f in enumerate(s.feet_names) if s.feet[i, 1] >= 0]
    return tuple(out)


def _inverse(length: np.ndarray) -> np.ndarray:
    """1/length for the fitness values; NaN without motion (compute_metrics' rule, MIN_MOTION_M)."""
    return np.where(length > MIN_MOTION_M, 1.0 / np.where(length > MIN_MOTION_M, length, 1.0), np.nan)


def statuses(got: dict[str, np.ndarray], bad: np.ndarray, top: np.ndarray, servo_coarse: np.ndarray) -> np.ndarray:
    """Each run's status, as twin.sim.trajectories gives it (servo_coarse: whether each run's step is
    too coarse for its spin servo)."""
    err = got["spin_error"]
    limit = SPEED_TOLERANCE[0] * top + SPEED_TOLERANCE[1]
    diverged = bad | (got["excursion"] > DIVERGED_EXCURSION_M) | (err > DIVERGED_SPIN_ERROR * top + 10.0)
    missed = err > limit
    return np.select([diverged, missed & servo_coarse, missed], ["diverged", "step_not_converged", "speed_not_reached"],
                     "ok").astype(object)


def servo_number(kv: float, gear: float, dt: float, inertia: np.ndarray) -> np.ndarray:
    return kv * gear ** 2 * dt / inertia


def servo_limit(integrator: str) -> float | None:
    return ENVELOPE.get(integrator, {}).get("servo")


def check_values(got: dict[str, np.ndarray]) -> np.ndarray:
    """check_measures' eight numbers per run, (n, 8), from the check reductions."""
    cols = []
    for y in ("x", "z"):
        hi, lo = got[f"check_{y}_run_max"], got[f"check_{y}_run_min"]
        cols += [hi, lo, (got[f"check_{y}_late_max"] - got[f"check_{y}_late_min"]) / 2]
    cols += [got["check_fx"], got["check_fz"]]
    return np.stack(cols, axis=1)


def check_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The step check's relative difference of a run (a) and its half-step repeat (b), per run."""
    scale = np.stack([np.maximum(abs(a[:, 0]), abs(a[:, 1]))] * 3 + [np.maximum(abs(a[:, 3]), abs(a[:, 4]))] * 3
                     + [np.maximum(a[:, 6], a[:, 7])] * 2, axis=1)
    return np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0), axis=1)


def metrics(got: dict[str, np.ndarray], status: np.ndarray, s: Slots, profiles, pi: np.ndarray, dt: float,
            arm: np.ndarray, windows: Windows) -> list[Metrics]:
    """compute_metrics' Metrics of each run from its reductions (runs not ok: Metrics.failed; a tub
    that did not move: no_motion's). profiles: the distinct profiles, pi each run's among them; arm:
    the farthest foot from the footprint centre at the start (m), where the model has feet."""
    n = len(status)
    ext = {(y, w): (got[f"{y}_{w}_max"], got[f"{y}_{w}_min"]) for y in ("x", "z") for w in ("tr", "st")}
    span_tr = sum((hi - lo for (y, w), (hi, lo) in ext.items() if w == "tr"), np.zeros(n))
    span_st = sum((hi - lo for (y, w), (hi, lo) in ext.items() if w == "st"), np.zeros(n))
    radial, margin = got["radial"], got["margin"]
    t = np.arange(int(got["nstep"])) * dt
    tops = [(p.top_rpm * RPM, spin_up_time(t, p.omega(t), p.top_rpm * RPM)) for p in profiles]
    top = np.array([x[0] for x in tops])[pi]
    cols = {
        "x_tr_max_mm": 1e3 * ext["x", "tr"][0], "x_tr_min_mm": 1e3 * ext["x", "tr"][1],
        "z_tr_max_mm": 1e3 * ext["z", "tr"][0], "z_tr_min_mm": 1e3 * ext["z", "tr"][1],
        "x_ss_amp_mm": 1e3 * (ext["x", "st"][0] - ext["x", "st"][1]) / 2,
        "z_ss_amp_mm": 1e3 * (ext["z", "st"][0] - ext["z", "st"][1]) / 2,
        "radial_max_mm": 1e3 * radial, "span_st_m": span_st, "span_tr_m": span_tr,
        "f1": _inverse(radial), "f2": _inverse(span_st), "f3": _inverse(span_st) + _inverse(span_tr),
        "stepping_margin_N": margin, "spin_rpm_steady": rpm_of(got["spin_st"] / got["spin_st_count"]),
        "spin_error_max_rpm": rpm_of(got["spin_error"]), "spin_up_s": _spin_up(got, top, dt),
        "spin_up_command_s": np.array([x[1] for x in tops])[pi]}
    extra_cols = _extra(got, s, n, arm)
    stepping = margin > 0
    held = stepping.copy()
    for k in CRITERIA_KEYS:
        if k in extra_cols:
            held &= extra_cols[k] > 0
    if "walked" in extra_cols:
        moved = extra_cols["walked"] | extra_cols.get("turned", np.zeros(n, bool))
        extra_cols["criterion_agrees"] = held != moved
    order = [f.name for f in dataclasses.fields(Metrics)][:18]  # positional: the fields before status and extra
    cols["stepping_ok"] = held
    rows = zip(*(cols[k].tolist() for k in order))
    extras = ([dict(zip(extra_cols, row)) for row in zip(*(v.tolist() for v in extra_cols.values()))] if extra_cols
              else [{} for _ in range(n)])
    still = {i: no_motion(windows, float(span_tr[i]), float(span_st[i]), float(radial[i]))
             for i in np.flatnonzero(~((span_tr > MIN_MOTION_M) & (span_st > MIN_MOTION_M) & (radial > MIN_MOTION_M)))}
    return [(still[i] if i in still else Metrics(*row, status="ok", extra=extra)) if st == "ok" else Metrics.failed(st)
            for i, (row, extra, st) in enumerate(zip(rows, extras, status))]


def _spin_up(got, top: np.ndarray, dt: float) -> np.ndarray:
    """spin_up_time from the first crossing of the level (its step, the speeds before and at it)."""
    k = got["spinup_step"].astype(np.int64)
    t0, t1 = (k - 1) * dt, k * dt
    level = SPIN_UP_FRACTION * top
    w0, w1 = got["spinup_before"], got["spinup_at"]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = t0 + (t1 - t0) * (level - w0) / (w1 - w0)
    return np.where(~(top > 0) | (k < 0), np.nan, np.where(k == 0, 0.0, between))


def _extra(got, s: Slots, n: int, arm: np.ndarray) -> dict[str, np.ndarray]:
    """extra_metrics' columns, in its order (criterion_agrees is added per run)."""
    out: dict[str, np.ndarray] = {}
    if "rock" in got:
        out.update(rock_x_max_deg=np.degrees(got["rock"]), roll_y_max_deg=np.degrees(got["roll"]),
                   yaw_z_max_deg=np.degrees(got["yaw"]), tilt_max_deg=np.degrees(got["tilt"]),
                   rock_x_ss_amp_deg=(np.degrees(got["rock_st_max"]) - np.degrees(got["rock_st_min"])) / 2)
    for end in ("front", "rear"):
        if f"{end}_radial" in got:
            out[f"{end}_x_ss_amp_mm"] = 1e3 * (got[f"{end}_x_st_max"] - got[f"{end}_x_st_min"]) / 2
            out[f"{end}_z_ss_amp_mm"] = 1e3 * (got[f"{end}_z_st_max"] - got[f"{end}_z_st_min"]) / 2
            out[f"{end}_radial_max_mm"] = 1e3 * got[f"{end}_radial"]
    for k in CRITERIA_KEYS:
        if k in got:
            out[k] = got[k]
    if "slide" in got:
        slide, lift = 1e3 * got["slide"], 1e3 * got["lift"]
        out.update(cabinet_slide_mm=slide, cabinet_final_slide_mm=1e3 * got["slide_final"], foot_lift_mm=lift,
                   walked=slide > WALK_THRESHOLD_MM, lifted=lift > LIFT_THRESHOLD_MM)
        if "cabinet_yaw" in got:
            out.update(cabinet_yaw_deg=np.degrees(got["cabinet_yaw"]),
                       turned=1e3 * got["cabinet_yaw"] * arm > WALK_THRESHOLD_MM)
        for f in s.feet_names:
            if f"touch_{f}" in got:
                out[f"{f}_min_normal_N"] = got[f"touch_{f}"]
    return out
