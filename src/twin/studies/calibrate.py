"""Calibration: fit the machine parameters the paper does not give to a column of
the paper's Table 2 (docs/paper.md#the-original-design-and-table-2).

Fitted: group mass m, unbalance mass m_u at the machine's fixed radius r (only the moment m_u r
and m enter the planar tub dynamics, so fixing r loses nothing; r stays a physical drum radius),
the initial unbalance angle beta0 and, on request, the ramp time constant tau of the paper's eq. 3.
Residuals are relative, (twin - target) / |target|, so "within 10 %" is their natural scale.

scipy.optimize.least_squares runs once per start, all starts in lockstep (one thread each): every
round, the points all running starts ask for (a residual, or the 2n points of a central-difference
Jacobian) go through ONE batched twin.evaluation.local.evaluate call.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from twin.core.design import Design, preset
from twin.core.errors import DivergedError, InputError
from twin.evaluation.local import evaluate
from twin.core.machine import Machine
from twin.core.metrics import METRIC_KEYS, TABLE2_KEYS, TABLE2_LABELS, Metrics, Windows, none_ok  # noqa: F401 (TABLE2_LABELS: read from here too)
from twin.model.twin_model import TwinModel, default_machine
from twin.core.profiles import SpinProfile
from twin.sim.simulation import SimOptions

# The paper's Table 2 (docs/paper.md), in the twin's signed convention (the paper lists minima as
# magnitudes "below 0"; the twin's *_min_mm are negative).
TABLE2 = {
    "rig": {"x_tr_max_mm": 8.9, "x_tr_min_mm": -9.0, "z_tr_max_mm": 7.3, "z_tr_min_mm": -7.5,
            "x_ss_amp_mm": 5.8, "z_ss_amp_mm": 5.1},
    "paper-sim": {"x_tr_max_mm": 10.93, "x_tr_min_mm": -10.46, "z_tr_max_mm": 7.75, "z_tr_min_mm": -7.13,
                  "x_ss_amp_mm": 4.45, "z_ss_amp_mm": 4.6},
}

PARAMS = ("group_mass_kg", "unbalance_mass_kg", "unbalance_angle_rad", "tau_s")
# Search bounds: a washer's oscillation group (tub, drum, motor, concrete counterweights) weighs
# tens of kg; a laundry unbalance is grams to kilograms; the ramp of a real motor takes 0.2-10 s.
# The angle is periodic: its bounds are wide so a start never sticks at +-pi; it is wrapped after.
BOUNDS = {"group_mass_kg": (10.0, 150.0), "unbalance_mass_kg": (1e-3, 5.0),
          "unbalance_angle_rad": (-4 * math.pi, 4 * math.pi), "tau_s": (0.2, 10.0)}
# Typical size of each parameter (least_squares x_scale, and the finite-difference step base).
SCALES = {"group_mass_kg": 10.0, "unbalance_mass_kg": 0.1, "unbalance_angle_rad": 1.0, "tau_s": 1.0}
# Central-difference step, as a fraction of SCALES (0.1 kg, 1 g, 0.01 rad, 0.01 s). The peak
# metrics wiggle by ~1e-3 (relative) as the spin's sampling phase at 5 ms shifts under the
# parabolic peak refinement, with a period of about 1 % in the parameters: a finer step measures
# those wiggles instead of the trend and least_squares stalls (seen with 1e-4; 1e-2 converged
# from every start tried).
FD_STEP = 1e-2
DIVERGED_RESIDUAL = 1e3  # a trial point whose run diverged: far worse than any real fit


# -- targets ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Target:
    """Table-2 values to fit (mm, signed), a subset of TABLE2_KEYS, and where they came from."""

    values: dict[str, float]
    source: str

    def __post_init__(self):
        check_target_values(self.values, self.source)

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(k for k in TABLE2_KEYS if k in self.values)

    def vector(self) -> np.ndarray:
        return np.array([self.values[k] for k in self.keys])


def check_target_values(values: dict, where: str) -> None:
    """InputError unless values maps Table-2 keys to finite numbers of the right sign."""
    if not isinstance(values, dict) or not values:
        raise InputError(f"{where}: target must be a non-empty object with keys from {', '.join(TABLE2_KEYS)}")
    unknown = sorted(set(values) - set(TABLE2_KEYS))
    if unknown:
        raise InputError(f"{where}: unknown target key(s) {unknown}; expected some of {', '.join(TABLE2_KEYS)}")
    for k, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{where}: target {k} must be a finite number, got {json.dumps(v)}")
        # Every window holds oscillation about equilibrium: maxima above zero, minima below.
        if k.endswith("_min_mm") and not v < 0:
            raise InputError(f"{where}: target {k} must be negative (signed, mm below 0), got {v}")
        if (k.endswith("_max_mm") or k.endswith("_amp_mm")) and not v > 0:
            raise InputError(f"{where}: target {k} must be > 0 mm, got {v}")


def load_target(name_or_path: str | Path) -> Target:
    """A Table-2 column by name ('rig', 'paper-sim') or a JSON file.

    The file holds any subset of TABLE2_KEYS at top level, or is a `twin simulate/estimate --json`
    output whose "metrics" object has them (its other metric keys are ignored).
    """
    name = str(name_or_path)
    if name in TABLE2:
        return Target(dict(TABLE2[name]), f"the paper's Table 2 ({name})")
    p = Path(name)
    if not p.is_file():
        raise InputError(f"`target` {name!r} is neither {' nor '.join(TABLE2)} nor an existing JSON file")
    try:
        data = json.loads(p.read_text())
    except OSError as e:
        raise InputError(f"cannot read target file {name!r}: {e.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"target file {name!r} is not valid JSON: {getattr(e, 'msg', e)}") from None
    if isinstance(data, dict) and isinstance(data.get("metrics"), dict):
        metrics = data["metrics"]
        unknown = sorted(set(metrics) - set(METRIC_KEYS) - set(TABLE2_KEYS))
        if unknown:
            raise InputError(f"target file {name!r}: unknown metric key(s) {unknown}")
        values = {k: metrics[k] for k in TABLE2_KEYS if k in metrics}
    elif isinstance(data, dict):
        values = {k: v for k, v in data.items() if not k.startswith("_")}  # "_comment" keys
    else:
        raise InputError(f"target file {name!r} must hold a JSON object")
    return Target(values, name)


# -- the fit ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Start:
    """One least-squares run: where it began and ended, and its cost 0.5 * sum(residual^2)."""

    x0: dict[str, float]
    x: dict[str, float]
    cost: float
    nfev: int
    njev: int
    status: int
    message: str


@dataclasses.dataclass(frozen=True)
class Calibration:
    """The best fit over all starts: the machine (and ramp tau), the twin's values and residuals."""

    machine: Machine
    tau_s: float
    fit_tau: bool
    design: Design  # with the fitted design variables (fit_design) at their fitted values
    target: Target
    metrics: Metrics
    cost: float
    starts: tuple[Start, ...]
    rounds: int
    simulations: int
    sensitivity: dict[str, float]  # norm of each parameter's Jacobian column (scaled), at the fit
    fit_design: tuple[str, ...] = ()  # the model's design variables fitted beside the machine

    def twin_values(self) -> dict[str, float]:
        return {k: float(getattr(self.metrics, k)) for k in TABLE2_KEYS}

    def residuals(self) -> dict[str, float]:
        """Relative residual (twin - target) / |target| of each fitted entry."""
        y = self.twin_values()
        return {k: (y[k] - t) / abs(t) for k, t in self.target.values.items()}

    def entries(self) -> list[dict]:
        y = self.twin_values()
        return [{"key": k, "target_mm": self.target.values[k], "twin_mm": y[k],
                 "error_mm": y[k] - self.target.values[k],
                 "relative_error": (y[k] - self.target.values[k]) / abs(self.target.values[k])}
                for k in self.target.keys]

    def fitted(self) -> dict[str, float]:
        m = self.machine
        out = {"group_mass_kg": m.group_mass_kg, "unbalance_mass_kg": m.unbalance_mass_kg,
               "unbalance_radius_m": m.unbalance_radius_m,
               "unbalance_moment_kg_m": m.unbalance_mass_kg * m.unbalance_radius_m,
               "eccentricity_mm": 1e3 * m.unbalance_mass_kg * m.unbalance_radius_m / m.group_mass_kg,
               "unbalance_angle_rad": m.unbalance_angle_rad,
               "unbalance_angle_deg": math.degrees(m.unbalance_angle_rad),
               "machine_mass_kg": m.machine_mass_kg, "tau_s": self.tau_s}
        out.update({v: self.design[v] for v in self.fit_design})
        return out

    def poorly_determined(self, ratio: float = 1e-2) -> list[str]:
        """Parameters the target hardly constrains (e.g. beta0 when only steady amplitudes are
        given): their scaled Jacobian column is below ratio times the largest one."""
        top = max(self.sensitivity.values())
        return [k for k, v in self.sensitivity.items() if not v > ratio * top]

    def machine_json(self, source: str) -> dict:
        """The fitted machine as a --machine file: Machine fields plus notes (keys starting with _)."""
        d = self.machine.as_dict()
        d["_source"] = source
        d["_fit"] = {"target": self.target.source, "design": self.design.as_dict(), "tau_s": self.tau_s,
                     "fit_tau": self.fit_tau, "fit_design": list(self.fit_design), "cost": self.cost,
                     "target_mm": self.target.values,
                     "twin_mm": {k: self.twin_values()[k] for k in self.target.keys},
                     "relative_residual": self.residuals()}
        if self.fit_tau:
            d["_note"] = f"fitted with ramp tau = {self.tau_s:.6g} s: pass --tau {self.tau_s:.6g} to reproduce"
        return d


class _Aborted(Exception):
    """Raised in a start's thread when another thread's batch evaluation failed."""


class _Lockstep:
    """Collects the evaluation requests of all running starts; the last to ask runs the batch."""

    def __init__(self, n: int, run_batch: Callable[[list[np.ndarray]], np.ndarray],
                 on_round: Callable[[int], None] | None = None):
        self._cond = threading.Condition()
        self._active = n
        self._pending: dict[int, list[np.ndarray]] = {}
        self._results: dict[int, np.ndarray] = {}
        self._run_batch = run_batch
        self._on_round = on_round
        self.error: BaseException | None = None
        self.rounds = 0
        self.simulations = 0

    def ask(self, start: int, points: list[np.ndarray]) -> np.ndarray:
        with self._cond:
            if self.error is not None:
                raise _Aborted
            self._pending[start] = points
            self._maybe_run()
            while start not in self._results and self.error is None:
                self._cond.wait()
            if self.error is not None:
                raise _Aborted
            return self._results.pop(start)

    def finish(self, start: int) -> None:
        with self._cond:
            self._active -= 1
            self._maybe_run()

    def fail(self, error: BaseException) -> None:
        with self._cond:
            if self.error is None:
                self.error = error
            self._cond.notify_all()

    def _maybe_run(self) -> None:
        if not self._pending or len(self._pending) < self._active or self.error is not None:
            return
        batch = sorted(self._pending.items())  # start order: deterministic batches
        self._pending.clear()
        points = [p for _, pts in batch for p in pts]
        try:
            rows = self._run_batch(points)
        except BaseException as e:  # noqa: BLE001 - handed to the caller's thread
            self.error = e
            self._cond.notify_all()
            return
        self.rounds += 1
        self.simulations += len(points)
        i = 0
        for start, pts in batch:
            self._results[start] = rows[i:i + len(pts)]
            i += len(pts)
        if self._on_round:
            self._on_round(len(points))
        self._cond.notify_all()


# The start scan: the transient peaks make the cost multimodal in beta0 and its basins narrow in
# mass (about +-15 %), so the grid is fine in both; m_u needs no grid (see pick_starts).
SCAN_ANGLES = 24  # beta0 every 15 degrees
SCAN_MASS_FACTORS = tuple(float(f) for f in np.geomspace(0.5, 2.0, 9))  # of the base mass, 19 % apart
SCAN_TAU_FACTORS = (0.5, 0.8, 1.25, 2.0)  # of the profile's tau, when it is fitted


def scan_points(base: Machine, tau_s: float, fit_tau: bool) -> list[dict[str, float]]:
    """The coarse grid the starts are picked from: beta0 all round, a few masses (and taus)."""
    masses = sorted({float(np.clip(f * base.group_mass_kg, *BOUNDS["group_mass_kg"])) for f in SCAN_MASS_FACTORS})
    taus = sorted({float(np.clip(f * tau_s, *BOUNDS["tau_s"])) for f in SCAN_TAU_FACTORS}) if fit_tau else [None]
    points = []
    for m in masses:
        for tau in taus:
            for j in range(SCAN_ANGLES):
                mu = float(np.clip(base.unbalance_mass_kg * m / base.group_mass_kg, *BOUNDS["unbalance_mass_kg"]))
                p = {"group_mass_kg": m, "unbalance_mass_kg": mu,
                     "unbalance_angle_rad": math.remainder(2 * math.pi * j / SCAN_ANGLES, 2 * math.pi)}
                if fit_tau:
                    p["tau_s"] = tau
                points.append(p)
    return points


def pick_starts(points: list[dict[str, float]], values: np.ndarray, target: np.ndarray, n: int) -> list[dict]:
    """The n best scan points, each with m_u rescaled to fit best, at least 180/n degrees apart.

    The tub's response is close to linear in the unbalance moment at a fixed mass, so the best
    m_u of a point is a one-variable linear least-squares scale of its run's values.
    """
    w = 1.0 / np.abs(target)
    y = values * w
    tw = target * w
    scale = np.einsum("ij,j->i", y, tw) / np.maximum(np.einsum("ij,ij->i", y, y), 1e-300)
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    cost = np.einsum("ij,ij->i", scale[:, None] * y - tw, scale[:, None] * y - tw)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    picked: list[dict] = []
    gap = math.pi / n
    for i in np.argsort(cost, kind="stable"):
        if not np.isfinite(cost[i]):
            break
        p = dict(points[i])
        if any(abs(math.remainder(p["unbalance_angle_rad"] - q["unbalance_angle_rad"], 2 * math.pi)) < gap - 1e-12
               for q in picked):
            continue
        p["unbalance_mass_kg"] = float(np.clip(p["unbalance_mass_kg"] * scale[i], *BOUNDS["unbalance_mass_kg"]))
        picked.append(p)
        if len(picked) == n:
            break
    if not picked:
        raise InputError("every run of the start scan diverged; check the base machine and the integrator")
    return picked


def _wrap(angle: float) -> float:
    return math.remainder(angle, 2 * math.pi)


def design_bounds(twin: TwinModel, name: str) -> tuple[float, float]:
    """The range a fitted design variable may take: its declared bounds, else its levels' span."""
    try:
        v = twin.contract.variable(name)
    except KeyError:
        raise InputError(f"`fit_design` {name!r} is not a variable of this model "
                         f"({', '.join(twin.variable_names) or 'none'})") from None
    if v.bounds is not None:
        return v.bounds
    if v.levels is not None:
        return v.levels[0], v.levels[-1]
    raise InputError(f"`fit_design` {name}: the variable declares no twin:bounds or twin:levels to fit within")


def calibrate(twin: TwinModel, target: Target, design: Design | None = None, machine: Machine | None = None,
              profile: SpinProfile | None = None, windows: Windows | None = None,
              options: SimOptions | None = None, fit_tau: bool = False, starts: int | Sequence[dict] = 6,
              max_nfev: int = 60, progress: Callable[[int], None] | None = None,
              fit_design: Sequence[str] = (),
              on_batch: Callable[[list[str], np.ndarray, np.ndarray], None] | None = None) -> Calibration:
    """Fit m, m_u (at the base machine's radius), beta0 and optionally tau to target.

    fit_design: design variables of the model fitted as well (within their declared bounds, from
    the design's value), e.g. a friction damper's friction.

    design defaults to the paper's original design; machine is the base whose other
    fields (radius, friction, cabinet mass = machine_mass - group_mass) are kept; profile gives the
    drive (tau is its start value when fit_tau). starts is a count (picked from a batched scan: scan_points, pick_starts) or a list
    of dicts of start values. progress(n) is called after each round with the simulations run;
    on_batch(names, points, residuals) after each round's batch with the fitted parameters' names,
    the points (n, names) and their relative residuals (n, target keys), e.g. for a live view.
    """
    design = design or (preset("paper") if twin.variable_names == preset("paper").names else twin.design)
    base = machine or default_machine(twin)
    profile = profile or SpinProfile()
    windows = windows or Windows.for_profile(profile)  # the library's default, as the CLI's
    windows.check(profile)
    options = options or SimOptions()
    if fit_tau and profile.kind == "table":
        raise InputError("`fit_tau=True` needs a ramp or updown profile (a table profile has no tau)")
    fit_design = tuple(dict.fromkeys(fit_design))
    bounds = dict(BOUNDS)
    scales = dict(SCALES)
    for v in fit_design:
        lo_v, hi_v = design_bounds(twin, v)
        bounds[v] = (lo_v, hi_v)
        scales[v] = (hi_v - lo_v) / 10
        if not lo_v <= design[v] <= hi_v:
            raise InputError(f"`fit_design` {v}: the design's {v} = {design[v]:g} lies outside its bounds "
                             f"{lo_v:g} .. {hi_v:g}")
    names = [p for p in PARAMS if p != "tau_s" or fit_tau] + list(fit_design)
    if isinstance(starts, int) and starts < 1:
        raise InputError(f"`starts` must be >= 1, got {starts}")
    lo = np.array([bounds[n][0] for n in names])
    hi = np.array([bounds[n][1] for n in names])
    x0s = [dict(s) for s in starts] if not isinstance(starts, int) else []
    for s in x0s:
        if sorted(s) != sorted(names):
            raise InputError(f"a start must give exactly {', '.join(names)}; got {', '.join(sorted(s))}")
        for n in names:
            v = s[n]
            if not isinstance(v, (int, float)) or not math.isfinite(v) or not (bounds[n][0] <= v <= bounds[n][1]):
                raise InputError(f"start {n} = {v!r} is outside its physical range {bounds[n][0]:g} .. {bounds[n][1]:g}")
    cabinet_kg = base.machine_mass_kg - base.group_mass_kg
    tkeys = target.keys
    tvec = target.vector()

    def machine_at(x: np.ndarray) -> Machine:
        p = dict(zip(names, x))
        return base.replace(group_mass_kg=p["group_mass_kg"], unbalance_mass_kg=p["unbalance_mass_kg"],
                            unbalance_angle_rad=p["unbalance_angle_rad"],
                            machine_mass_kg=cabinet_kg + p["group_mass_kg"])

    def profile_at(x: np.ndarray) -> SpinProfile:
        return profile.replace(tau_s=float(x[names.index("tau_s")])) if fit_tau else profile

    def design_at(x: np.ndarray) -> Design:
        return design.replace(**{v: float(x[names.index(v)]) for v in fit_design}) if fit_design else design

    def run_batch(points: list[np.ndarray]) -> np.ndarray:
        got = evaluate(twin, [design_at(x) for x in points], [machine_at(x) for x in points],
                       [profile_at(x) for x in points], windows, options)
        y = np.array([[getattr(g, k) for k in tkeys] for g in got], float)
        r = (y - tvec) / np.abs(tvec)
        r = np.where(np.isfinite(r), r, DIVERGED_RESIDUAL)
        if on_batch is not None:
            on_batch(list(names), np.array(points, float), r)
        return r

    scanned = 0
    if isinstance(starts, int):  # one batched scan of a coarse grid, then the best distinct points
        grid = scan_points(base, profile.tau_s, fit_tau)
        for p in grid:
            p.update({v: design[v] for v in fit_design})
        got = evaluate(twin, [design], [machine_at(np.array([p[n] for n in names])) for p in grid],
                       [profile_at(np.array([p[n] for n in names])) for p in grid], windows, options)
        if progress:
            progress(len(grid))
        scanned = len(grid)
        dead = none_ok((g.status for g in got), "run of the start scan",
                       "there is nothing to fit from; check the base machine and the integrator")
        if dead:  # an untrusted run, not a bad input
            raise DivergedError(dead)
        values = np.array([[getattr(g, k) for k in tkeys] for g in got], float)
        x0s = pick_starts(grid, values, tvec, starts)

    steps = np.array([FD_STEP * scales[n] for n in names])

    lo_b, hi_b = lo, hi

    def fd_points(x: np.ndarray) -> list[np.ndarray]:
        """x +- one step per parameter, kept inside the bounds (one-sided at a bound)."""
        pts = []
        for j in range(len(names)):
            e = np.zeros(len(names))
            e[j] = steps[j]
            pts += [np.minimum(x + e, hi_b), np.maximum(x - e, lo_b)]
        return pts

    def jac_at(x: np.ndarray, rows: np.ndarray) -> np.ndarray:
        span = np.minimum(x + steps, hi_b) - np.maximum(x - steps, lo_b)  # the step actually taken
        return ((rows[0::2] - rows[1::2]) / span[:, None]).T

    lock = _Lockstep(len(x0s), run_batch, progress)
    results: list = [None] * len(x0s)

    def worker(i: int) -> None:
        try:
            results[i] = least_squares(
                lambda x: lock.ask(i, [x])[0], np.array([x0s[i][n] for n in names], float),
                jac=lambda x: jac_at(x, lock.ask(i, fd_points(x))), bounds=(lo, hi),
                x_scale=np.array([scales[n] for n in names]), max_nfev=max_nfev, method="trf")
        except _Aborted:
            pass
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            lock.fail(e)
        finally:
            lock.finish(i)

    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(len(x0s))]
    try:
        for t in threads:
            t.start()
        for t in threads:
            while t.is_alive():
                t.join(0.2)
    except KeyboardInterrupt:
        lock.fail(KeyboardInterrupt())
        raise
    if lock.error is not None:
        raise lock.error
    done = [Start(x0=x0s[i], x={n: float(_wrap(v) if n == "unbalance_angle_rad" else v)
                                 for n, v in zip(names, r.x)}, cost=float(r.cost), nfev=int(r.nfev),
                  njev=int(r.njev or 0), status=int(r.status), message=str(r.message))
            for i, r in enumerate(results)]
    best_i = int(np.argmin([s.cost for s in done]))
    best = results[best_i]
    x = best.x.copy()
    if "unbalance_angle_rad" in names:
        k = names.index("unbalance_angle_rad")
        x[k] = _wrap(x[k])
    fitted = machine_at(x)
    tau = float(x[names.index("tau_s")]) if fit_tau else profile.tau_s
    fitted_design = design_at(x)
    metrics = evaluate(twin, [fitted_design], [fitted], profile.replace(tau_s=tau), windows, options)[0]
    if metrics.status != "ok":
        raise DivergedError(f"the best fit's simulation did not run cleanly ({metrics.status}); check the target and "
                            "the integrator settings")
    col = np.linalg.norm(best.jac * np.array([scales[n] for n in names]), axis=0)
    return Calibration(machine=fitted, tau_s=tau, fit_tau=fit_tau, design=fitted_design, target=target,
                       metrics=metrics, cost=float(best.cost), starts=tuple(done), rounds=lock.rounds,
                       simulations=scanned + lock.simulations + 1, sensitivity=dict(zip(names, map(float, col))),
                       fit_design=fit_design)
