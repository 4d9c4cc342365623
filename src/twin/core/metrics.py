"""Vibration measures of a trajectory (docs/paper.md: Table 2, the fitness functions, the stepping constraint): Table-2 extremes, spans, f1-f3, stepping."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from twin.core.errors import InputError
from twin.core.profiles import SpinProfile
from twin.core.units import GRAVITY, RPM, rpm_of

if TYPE_CHECKING:
    from twin.core.trajectory import Trajectory


@runtime_checkable
class Scored(Protocol):
    """What a study reads of one design's result, whatever scored it: Metrics (one run) or a load
    set's result (twin.evaluation.loads.LoadResult, many runs aggregated)."""

    status: str

    @property
    def feasible(self) -> bool: ...

    def fitness(self, name: str) -> float: ...

    def as_dict(self) -> dict: ...

METRIC_KEYS = ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm",
               "radial_max_mm", "span_st_m", "span_tr_m", "f1", "f2", "f3", "stepping_ok", "stepping_margin_N",
               "spin_rpm_steady", "spin_error_max_rpm", "spin_up_s", "spin_up_command_s")
TABLE2_KEYS = METRIC_KEYS[:6]  # the paper's Table 2: transient extremes and steady amplitudes of x and z (mm)
# What each measure is called wherever it is shown (tables, recordings); the 3D and floor measures after.
LABELS = {
    "x_tr_max_mm": "x transient max (mm)", "x_tr_min_mm": "x transient min (mm)",
    "z_tr_max_mm": "z transient max (mm)", "z_tr_min_mm": "z transient min (mm)",
    "x_ss_amp_mm": "x steady amplitude (mm)", "z_ss_amp_mm": "z steady amplitude (mm)",
    "radial_max_mm": "radial max (mm)", "span_st_m": "Span_st (m)", "span_tr_m": "Span_tr (m)",
    "f1": "f1 (1/m)", "f2": "f2 (1/m)", "f3": "f3 (1/m)",
    "stepping_margin_N": "stepping margin (N)", "stepping_ok": "stepping check",
    "spin_rpm_steady": "steady spin, as run (rpm)", "spin_error_max_rpm": "worst spin error (rpm)",
    "spin_up_s": "spin-up to 95 % (s)", "spin_up_command_s": "command at 95 % (s)",
}
FEET_LABELS = {  # a model with feet: the 3D stepping criteria; a cabinet free on them: what the feet did
    "translational_margin_N": "translational margin (N)", "rotational_margin_Nm": "rotational margin (N m)",
    "lift_margin_N": "lift margin (N)", "cabinet_slide_mm": "cabinet slide (mm)",
    "cabinet_yaw_deg": "cabinet yaw (deg)", "foot_lift_mm": "foot lift (mm)", "walked": "walked",
    "turned": "turned", "lifted": "lifted",
}
TABLE2_LABELS = {k: LABELS[k].removesuffix(" (mm)") for k in TABLE2_KEYS}  # the paper's row names
FITNESS = ("f1", "f2", "f3")  # the paper's fitness functions (docs/paper.md#fitness-and-the-stepping-constraint)
MIN_WINDOW_SAMPLES = 10
MIN_STEADY_PERIODS = 2.0  # the steady window must hold this many turns of the drum
STEADY_SPEED_TOLERANCE = 0.02  # ... at a commanded speed that varies less than this (relative) over it
SPIN_UP_FRACTION = 0.95  # spin-up time: when the drum (and its command) first reach this share of the top speed


TRANSIENT_S = (0.0, 5.0)  # the default transient window (s): the paper's spin-up
STEADY_S = 2.0  # the default steady window's length (s): a run's last 2 s (an updown profile's: before the stop)


@dataclasses.dataclass(frozen=True)
class Windows:
    """Transient window [a, b) and steady window [a, b] in seconds; the defaults (TRANSIENT_S, the last
    STEADY_S of the default 12 s run) are the one home of the default windows: Windows.for_profile
    places them for any run, and every command and API function takes them from there."""

    transient: tuple[float, float] = TRANSIENT_S
    steady: tuple[float, float] = (SpinProfile.duration_s - STEADY_S, SpinProfile.duration_s)

    def __post_init__(self):
        for name in ("transient", "steady"):
            a, b = getattr(self, name)
            if not (math.isfinite(a) and math.isfinite(b)) or a < 0 or b <= a:
                raise InputError(f"{name} window must be A:B with 0 <= A < B, got {a}:{b}")

    @classmethod
    def for_profile(cls, profile) -> "Windows":
        """The default windows of a run (the one rule the API and the CLI share): the transient
        TRANSIENT_S, the steady window the run's last STEADY_S (an updown profile's: before the drum stops).
        profile: a SpinProfile, a list of them (one duration: theirs; several: the 12 s default), or None."""
        if isinstance(profile, (list, tuple)):
            durations = {(p.duration_s, p.kind, p.down_at_s) for p in profile}
            profile = profile[0] if len(durations) == 1 else None
        if profile is None:
            return cls()
        end = profile.down_at_s if profile.kind == "updown" else profile.duration_s
        return cls(steady=(max(0.0, end - STEADY_S), end))

    def check(self, profile_or_duration, require_steady: bool = False) -> None:
        """InputError unless both windows lie inside the run and, given the profile, the steady
        window holds at least MIN_STEADY_PERIODS turns of the drum. require_steady (for a window
        placed by default, not by the user): the commanded speed must also be steady over it."""
        profile = None if isinstance(profile_or_duration, (int, float)) else profile_or_duration
        duration_s = float(profile_or_duration) if profile is None else profile.duration_s
        for name in ("transient", "steady"):
            a, b = getattr(self, name)
            if b > duration_s + 1e-9:
                raise InputError(f"{name} window {a}:{b} s ends after the run ({duration_s} s)")
        if profile is None:
            return
        a, b = self.steady
        w = np.abs(profile.omega(np.linspace(a, b, 401)))
        top = float(w.max())
        if require_steady and top > 0 and float(w.max() - w.min()) > STEADY_SPEED_TOLERANCE * top:
            raise InputError(f"steady window {a:g}:{b:g} s does not lie at a steady spin speed: the command runs from "
                             f"{rpm_of(w.min()):.0f} to {rpm_of(top):.0f} rpm over it "
                             f"(more than {100 * STEADY_SPEED_TOLERANCE:g} %); give `steady=(A, B)` or move `down_at_s`")
        if top > 0 and (b - a) * float(w.mean()) / (2 * math.pi) < MIN_STEADY_PERIODS:
            raise InputError(f"steady window {a:g}:{b:g} s holds only {(b - a) * w.mean() / (2 * math.pi):.2g} turns "
                             f"of the drum; it needs at least {MIN_STEADY_PERIODS:g} to measure an amplitude")

    def as_dict(self) -> dict:
        return {"transient_s": list(self.transient), "steady_s": list(self.steady)}


@dataclasses.dataclass(frozen=True)
class Metrics:
    """The paper's Table 2 measures (docs/paper.md) (mm, signed: *_min_mm is below zero when the tub goes negative),
    spans (m), fitness values f1-f3 (1/m) and the stepping check.

    stepping_margin_N = min over t of (f_ver + M g) fc - |f_hor|, with f_ver the dynamic vertical
    force of the suspension on the cabinet, positive downward, and f_hor the horizontal one;
    the design passes (stepping_ok) when the margin stays above zero. Diverged runs hold NaN.
    """

    x_tr_max_mm: float
    x_tr_min_mm: float
    z_tr_max_mm: float
    z_tr_min_mm: float
    x_ss_amp_mm: float
    z_ss_amp_mm: float
    radial_max_mm: float
    span_st_m: float
    span_tr_m: float
    f1: float
    f2: float
    f3: float
    stepping_ok: bool
    stepping_margin_N: float
    spin_rpm_steady: float = math.nan  # the drum's mean speed over the steady window, as it ran
    spin_error_max_rpm: float = math.nan  # its worst distance from the spin profile over the run
    spin_up_s: float = math.nan  # when the drum first reached SPIN_UP_FRACTION of the profile's top speed
    spin_up_command_s: float = math.nan  # ... and when the command itself did
    status: str = "ok"
    extra: dict = dataclasses.field(default_factory=dict)  # 3D and floor measures (extra_metrics)
    message: str = ""  # why a run that is not ok has no measures (a no_motion run's; a trajectory's is its own)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in METRIC_KEYS} | self.extra

    @property
    def feasible(self) -> bool:
        """The run counts (see feasible): it ran cleanly and the cabinet does not step."""
        return bool(feasible(self.status, self.stepping_ok))

    def fitness(self, name: str) -> float:
        """f1, f2 or f3; 0 for a dead member (a run not ok, e.g. diverged or no_motion, or one
        that steps), as the paper's GA treats it."""
        if not self.feasible:
            return 0.0
        v = float(getattr(self, name))
        return v if math.isfinite(v) else 0.0

    @classmethod
    def failed(cls, status: str = "diverged", message: str = "") -> "Metrics":
        """The measures of a run that is not ok (diverged, speed not reached, no motion, ...): all NaN."""
        nan = float("nan")
        return cls(*([nan] * 12), stepping_ok=False, stepping_margin_N=nan, status=status, message=message)

    diverged = failed


def feasible(status, stepping_ok):
    """Whether runs count for a design ranking: status ok (a trusted run) and the stepping criterion
    met. The one statement of the rule: status and stepping_ok may be scalars (one Metrics) or
    arrays (a results table's columns, giving a boolean array)."""
    if isinstance(status, str):
        return status == "ok" and bool(stepping_ok)
    return (np.asarray(status) == "ok") & np.asarray(stepping_ok, dtype=bool)


def count_statuses(statuses) -> str:
    """Runs counted by status, by name ("3 ok, 5 step_not_converged"), ok first, then the commonest."""
    import collections

    counts = collections.Counter(statuses)
    order = sorted(counts, key=lambda s: (s != "ok", -counts[s], s))
    return ", ".join(f"{counts[s]:,} {s}" for s in order) or "no runs"


def none_ok(statuses, what: str, then: str = "there is no best design to report") -> str | None:
    """The one line an all-dead run ends with (no design ran cleanly, counted by status), or None."""
    statuses = list(statuses)
    if any(s == "ok" for s in statuses):
        return None
    return f"no {what} ran cleanly ({count_statuses(statuses)}): {then}"


def peak(t: np.ndarray, y: np.ndarray, mask: np.ndarray, sign: float) -> float:
    """Extreme (max for sign +1, min for -1) of y over the mask, refined by a parabola through the
    three samples around it (a sampled sine's peak would otherwise sit up to a few % low). The one
    home of this rule: the metrics, the measurement's signals and the step check all take peaks so."""
    idx = np.flatnonzero(mask)
    i = idx[np.argmax(sign * y[idx])]
    v = sign * y[i]
    if idx[0] < i < idx[-1]:
        a, b, c = sign * y[i - 1], v, sign * y[i + 1]
        den = a - 2 * b + c
        if den < 0:
            v = b - (a - c) ** 2 / (8 * den)
    return float(sign * v)


MIN_MOTION_M = 1e-9  # below this the tub did not move: 1/span would rank float noise
NO_MOTION = "no_motion"  # the status of a run whose tub did not move measurably: f1-f3 are undefined
# Every status a run can end with (twin.sim.trajectories, twin.sim.checks, twin.evaluation.genes and
# this module set them): what a results file read back may hold.
STATUSES = ("ok", "diverged", "speed_not_reached", "step_not_converged", NO_MOTION, "profile_not_steady")


def no_motion(windows: Windows, span_tr: float, span_st: float, radial: float) -> Metrics | None:
    """The Metrics of a run whose tub did not move measurably (a window's span or the largest
    excursion, m, not above MIN_MOTION_M: f1-f3 undefined), else None."""
    still = next((f"over the {name} window {a:g}:{b:g} s (span {v:.3g} m)" for name, (a, b), v in
                  (("transient", windows.transient, span_tr), ("steady", windows.steady, span_st))
                  if not v > MIN_MOTION_M), None)
    if still is not None or not radial > MIN_MOTION_M:
        return Metrics.failed(NO_MOTION, f"the tub did not move measurably {still or f'(excursion {radial:.3g} m)'}, "
                                         f"below {MIN_MOTION_M:g} m: f1-f3 are undefined; check that the drum turns "
                                         "(rpm) and carries an unbalance (mass, radius)")
    return None


def _inverse(length_m: float) -> float:
    """1/length for the fitness values; NaN when there is no motion to measure."""
    return 1.0 / length_m if length_m > MIN_MOTION_M else float("nan")


def stepping_margin(f_hor: np.ndarray, f_ver: np.ndarray, machine_mass_kg: float, friction: float) -> np.ndarray:
    """(f_ver + M g) fc - |f_hor| at each time (N): > 0 means friction holds the cabinet (eq. 21)."""
    return (f_ver + machine_mass_kg * GRAVITY) * friction - np.abs(f_hor)


def spin_up_time(t: np.ndarray, speed: np.ndarray, top: float, fraction: float = SPIN_UP_FRACTION) -> float:
    """First time |speed| reaches fraction x top (rad/s), linear between samples; NaN if never (or top 0).

    top is the profile's top speed (SpinProfile.top_rpm), so a run too short to get there has none."""
    level = fraction * top
    w = np.abs(speed)
    hit = np.flatnonzero(w >= level)
    if not top > 0 or not hit.size:
        return math.nan
    i = int(hit[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (t[i] - t[i - 1]) * (level - w[i - 1]) / (w[i] - w[i - 1]))


def window_masks(t: np.ndarray, windows: Windows) -> tuple[np.ndarray, np.ndarray]:
    """The samples of the transient window [a, b) and of the steady window [a, b] (1e-9 s slack: sample
    times are multiples of the step in floating point)."""
    eps = 1e-9
    tr = (t >= windows.transient[0] - eps) & (t < windows.transient[1] - eps)
    st = (t >= windows.steady[0] - eps) & (t <= windows.steady[1] + eps)
    return tr, st


def extremes(t: np.ndarray, x: np.ndarray, z: np.ndarray, tr: np.ndarray,
             st: np.ndarray) -> dict[tuple[str, str], tuple[float, float]]:
    """(max, min) of x and z (m) over the transient (tr) and steady (st) samples, each a refined peak:
    what Table 2 and the spans are made of."""
    return {(name, w): (peak(t, y, mask, +1), peak(t, y, mask, -1))
            for name, y in (("x", x), ("z", z)) for w, mask in (("tr", tr), ("st", st))}


def table2(ext: dict[tuple[str, str], tuple[float, float]]) -> dict[str, float]:
    """The paper's Table 2 (mm) from extremes(): signed transient extremes, steady amplitudes
    (max - min) / 2. The one definition: the metrics and the measurement chain both take it."""
    out = {}
    for name in ("x", "z"):
        out[f"{name}_tr_max_mm"], out[f"{name}_tr_min_mm"] = (1e3 * v for v in ext[name, "tr"])
        out[f"{name}_ss_amp_mm"] = 1e3 * (ext[name, "st"][0] - ext[name, "st"][1]) / 2
    return {k: out[k] for k in TABLE2_KEYS}


def compute_metrics(traj: Trajectory, windows: Windows | None = None) -> Metrics:
    """The paper's measures of one trajectory, with the transient/steady windows given (None: the
    run's default windows, Windows.for_profile)."""
    windows = windows or Windows.for_profile(traj.profile)
    if not traj.ok:
        return Metrics.failed(traj.status)
    t = traj.t
    tr, st = window_masks(t, windows)
    if tr.sum() < MIN_WINDOW_SAMPLES or st.sum() < MIN_WINDOW_SAMPLES:
        raise InputError(f"transient and steady windows must each hold at least {MIN_WINDOW_SAMPLES} samples "
                         f"(they hold {int(tr.sum())} and {int(st.sum())} at dt = {t[1] - t[0]:g} s)")
    ext = extremes(t, traj.x, traj.z, tr, st)
    span_tr = sum(hi - lo for (n, w), (hi, lo) in ext.items() if w == "tr")
    span_st = sum(hi - lo for (n, w), (hi, lo) in ext.items() if w == "st")
    radial = peak(t, np.hypot(traj.x, traj.z), np.ones_like(t, bool), +1)
    still = no_motion(windows, span_tr, span_st, radial)
    if still is not None:
        return still
    margin_t = stepping_margin(traj.f_hor, traj.f_ver, traj.machine.machine_mass_kg, traj.machine.friction)
    margin = float(np.min(margin_t))
    extra = extra_metrics(traj, st, stepping_ok=bool(margin > 0))
    held = margin > 0 and all(extra[k] > 0 for k in CRITERIA_KEYS if k in extra)
    top = traj.profile.top_rpm * RPM
    return Metrics(
        **table2(ext),
        radial_max_mm=1e3 * radial, span_st_m=span_st, span_tr_m=span_tr,
        f1=_inverse(radial), f2=_inverse(span_st), f3=_inverse(span_st) + _inverse(span_tr),
        stepping_ok=bool(held), stepping_margin_N=margin,
        spin_rpm_steady=rpm_of(float(np.mean(traj.spin[st]))),
        spin_error_max_rpm=rpm_of(traj.spin_error_max),
        spin_up_s=spin_up_time(t, traj.spin, top), spin_up_command_s=spin_up_time(t, traj.spin_command, top),
        extra=extra,
    )


CRITERIA_KEYS = ("translational_margin_N", "rotational_margin_Nm", "lift_margin_N")  # twin.core.criteria.KEYS
FLAG_KEYS = ("walked", "lifted", "turned", "criterion_agrees")  # the extra measures that are yes or no
WALK_THRESHOLD_MM = 1.0  # a cabinet that slides further than this over the run has walked
LIFT_THRESHOLD_MM = 0.1  # a foot that rises further than this has left the floor


def rotation_vectors(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (rad) of unit quaternions (w, x, y, z) relative to the first one."""
    w0, v0 = q[0, 0], -q[0, 1:]
    w, v = q[:, 0], q[:, 1:]
    rw = w0 * w - v @ v0
    rv = w0 * v + w[:, None] * v0 + np.cross(v0, v)
    rv = rv * np.where(rw < 0, -1.0, 1.0)[:, None]
    n = np.linalg.norm(rv, axis=1)
    angle = 2.0 * np.arctan2(n, np.abs(rw))
    return rv * np.where(n > 0, angle / np.where(n > 0, n, 1.0), 2.0)[:, None]


def _mul_quat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products a b (w, x, y, z), row by row."""
    aw, av, bw, bv = a[..., :1], a[..., 1:], b[..., :1], b[..., 1:]
    return np.concatenate([aw * bw - np.sum(av * bv, axis=-1, keepdims=True),
                           aw * bv + bw * av + np.cross(av, bv)], axis=-1)


def tub_in_cabinet(tub_quat: np.ndarray, cabinet_quat: np.ndarray | None) -> np.ndarray:
    """The tub's orientation (w, x, y, z, (..., 4)) in its cabinet, which may turn on its feet (cabinet_quat
    None: a fixed cabinet, world and cabinet axes alike); rotation_vectors of it give rock, roll and yaw."""
    if cabinet_quat is None:
        return tub_quat
    return _mul_quat(cabinet_quat * np.array([1.0, -1.0, -1.0, -1.0]), tub_quat)


def extra_metrics(traj: Trajectory, steady: np.ndarray, stepping_ok: bool | None = None) -> dict:
    """Measures of 3D models (tub rotations, front/rear motion) and of cabinets on feet (walking).

    rock_x: rotation about x (front-back rocking); roll_y: about the drum axis; yaw_z: about the
    vertical; tilt: angle of the drum axis from its rest direction (the wobble). Angles in degrees, of
    the tub in its cabinet. On feet: slide, yaw (turned: the farthest foot moved more than the walking
    threshold by it), lift and each foot's least normal force; criterion_agrees says whether the
    stepping criteria (stepping_ok) and the feet (walked or turned) tell the same story. A model with
    its feet declared also gets the 3D criteria (criteria_3d).
    """
    out: dict = {}
    q = traj.extra.get("tub_quat")
    if q is not None:
        q = tub_in_cabinet(q, traj.extra.get("cabinet_quat"))
        rv = np.degrees(rotation_vectors(q))
        out.update(rock_x_max_deg=float(np.abs(rv[:, 0]).max()), roll_y_max_deg=float(np.abs(rv[:, 1]).max()),
                   yaw_z_max_deg=float(np.abs(rv[:, 2]).max()))
        rel = _mul_quat(np.broadcast_to(q[0] * np.array([1.0, -1.0, -1.0, -1.0]), q.shape), q)  # from rest
        yy = 1.0 - 2.0 * (rel[:, 1] ** 2 + rel[:, 3] ** 2)  # y-y entry of the rotation from rest
        out["tilt_max_deg"] = float(np.degrees(np.arccos(np.clip(yy, -1.0, 1.0))).max())
        out["rock_x_ss_amp_deg"] = float(np.ptp(rv[steady, 0]) / 2)
    for end in ("front", "rear"):
        p = traj.extra.get(f"tub_{end}_pos")
        if p is not None:
            p = p - p[0]
            out[f"{end}_x_ss_amp_mm"] = float(1e3 * np.ptp(p[steady, 0]) / 2)
            out[f"{end}_z_ss_amp_mm"] = float(1e3 * np.ptp(p[steady, 2]) / 2)
            out[f"{end}_radial_max_mm"] = float(1e3 * np.hypot(p[:, 0], p[:, 2]).max())
    out.update(criteria_3d(traj))
    cab = traj.extra.get("cabinet_pos")
    if cab is not None:
        slide = np.hypot(cab[:, 0] - cab[0, 0], cab[:, 1] - cab[0, 1])
        feet = {k[5:-4]: v for k, v in traj.extra.items() if k.startswith("foot_") and k.endswith("_pos")}
        lift = (max(float((f[:, 2] - f[0, 2]).max()) for f in feet.values()) if feet
                else float((cab[:, 2] - cab[0, 2]).max()))
        walked = bool(1e3 * slide.max() > WALK_THRESHOLD_MM)
        out.update(cabinet_slide_mm=float(1e3 * slide.max()), cabinet_final_slide_mm=float(1e3 * slide[-1]),
                   foot_lift_mm=1e3 * lift, walked=walked, lifted=bool(1e3 * lift > LIFT_THRESHOLD_MM))
        moved = walked
        q = traj.extra.get("cabinet_quat")
        if q is not None:
            yaw = np.abs(yaw_angles(q))
            arm = (float(np.linalg.norm(traj.extra["feet_xy_m"][0], axis=-1).max()) if "feet_xy_m" in traj.extra
                   else 0.0)
            turned = bool(1e3 * float(yaw.max()) * arm > WALK_THRESHOLD_MM)
            out.update(cabinet_yaw_deg=float(np.degrees(yaw.max())), turned=turned)
            moved = walked or turned
        for foot in feet:
            touch = traj.extra.get(f"twin_touch_{foot}")
            if touch is not None:
                out[f"{foot}_min_normal_N"] = float(touch.min())
        if stepping_ok is not None:  # the paper's criterion and, with feet, the 3D ones
            held = stepping_ok and all(out[k] > 0 for k in CRITERIA_KEYS if k in out)
            out["criterion_agrees"] = bool(held != moved)
    return out


def yaw_angles(q: np.ndarray) -> np.ndarray:
    """Heading change (rad) about the vertical of unit quaternions (w, x, y, z) from the first one:
    the angle the body's x axis has turned through, seen from above."""
    rv_w, rv_v = q[0, 0], -q[0, 1:]
    w, v = q[:, 0], q[:, 1:]
    rw = rv_w * w - v @ rv_v
    rvec = rv_w * v + w[:, None] * rv_v + np.cross(rv_v, v)
    # x axis of the relative rotation, in the first frame: R[:, 0]
    x0 = 1 - 2 * (rvec[:, 1] ** 2 + rvec[:, 2] ** 2)
    x1 = 2 * (rvec[:, 0] * rvec[:, 1] + rw * rvec[:, 2])
    return np.arctan2(x1, x0)


def criteria_3d(traj: Trajectory) -> dict:
    """The 3D stepping criteria (twin.core.criteria) of a run whose model declares its feet, least over the
    run; {} for a model without feet."""
    load = traj.extra.get("cabinet_load_N")
    if load is None:
        return {}
    from twin.core.criteria import margins

    got = margins(traj.extra["feet_xy_m"], load, traj.extra["cabinet_load_Nm"], traj.machine.friction)
    return {k: float(np.min(got[k])) for k in CRITERIA_KEYS}
