"""The safe spin-speed envelope of a design: stepping margin and tub excursion over unbalance x top speed.

The whole grid (every unbalance mass at every top speed; the spin profile otherwise as given) is
ONE batched evaluation. A grid point is safe when its run is ok, the cabinet does not walk (the
stepping criteria hold: the paper's, and the 3D ones where the model has feet; on a cabinet on feet
the feet must not have walked or turned either) and
the tub's largest excursion over the run stays within the clearance. The highest safe speed of an
unbalance mass is the largest grid speed whose run is safe (None: no grid speed is): each grid run
is a whole spin-up, through every lower speed, so it is the top speed firmware may pick. A lower
top speed is not always the safer one (the drum passes the suspension's resonance more slowly on
a gentler ramp), so the unsafe grid speeds below it are reported too (unsafe_below_rpm).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Scored, Windows
from twin.evaluation.backend import overrides
from twin.evaluation.loads import LoadResult, check_not_overridden
from twin.model.twin_model import TwinModel, default_machine
from twin.core.profiles import SpinProfile
from twin.sim.simulation import SimOptions

CLEARANCE_NUMERIC = "twin:clearance_mm"  # <numeric name="twin:clearance_mm" data="..."/> in a model's <custom>
DEFAULT_CLEARANCE_MM = 25.0  # an estimate: 20-30 mm of tub-cabinet clearance, none found in print (docs/paper.md)
DEFAULT_MASSES_KG = tuple(round(0.2 * i, 10) for i in range(1, 11))  # 0.2 ... 2.0 kg
DEFAULT_RPMS = tuple(float(r) for r in range(400, 1401, 100))  # 400 ... 1400 rpm


def clearance_of(twin: TwinModel) -> tuple[float, str]:
    """(the model's tub clearance in mm, where it comes from): its twin:clearance_mm, else the estimate."""
    n = twin.spec().numeric(CLEARANCE_NUMERIC)
    if n is None or not len(n.data):
        return DEFAULT_CLEARANCE_MM, "an estimate within 20-30 mm, none found in print"
    value = float(n.data[0])
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{twin.where}: {CLEARANCE_NUMERIC} must be > 0 mm, got {value:g}")
    return value, f"{twin.where} ({CLEARANCE_NUMERIC})"


def runs_of(m: Scored) -> tuple[Metrics, ...]:
    """The runs a grid point's result holds: one, or a load set's cases (LoadResult)."""
    return tuple(m.metrics) if isinstance(m, LoadResult) else (m,)


def excursion_mm(m: Scored) -> float:
    """The tub's largest excursion from rest over the run (mm): its centre, and on a 3D tub its ends;
    over a load set's cases, the largest of them."""
    return max(max([r.radial_max_mm] + [r.extra[k] for k in ("front_radial_max_mm", "rear_radial_max_mm")
                                        if k in r.extra]) for r in runs_of(m))


def _moved(m: Scored, key: str) -> bool:
    return any(bool(r.extra.get(key)) for r in runs_of(m))


def problems(m: Scored, clearance_mm: float) -> tuple[str, ...]:
    """Why a grid point is not safe (empty: it is): its status, steps, walks, clearance (over a load
    set's cases: the first case's status that is not ok, else every reason any case has)."""
    if m.status != "ok":
        return (m.status,)
    out = []
    if not m.feasible:  # a clean run that is not feasible: its stepping criteria fail
        out.append("steps")
    if _moved(m, "walked"):
        out.append("walks")
    if _moved(m, "turned"):
        out.append("turns")
    if not excursion_mm(m) <= clearance_mm:
        out.append("clearance")
    return tuple(out)


def highest_safe(rpms: Sequence[float], safe: Sequence[bool]) -> float | None:
    """The largest speed whose run is safe (rpms increasing); None if none is."""
    ok = [float(r) for r, s in zip(rpms, safe) if s]
    return ok[-1] if ok else None


def unsafe_below(rpms: Sequence[float], safe: Sequence[bool]) -> list[float]:
    """The unsafe speeds below the highest safe one (gaps a speed limit alone would not show)."""
    top = highest_safe(rpms, safe)
    return [] if top is None else [float(r) for r, s in zip(rpms, safe) if r < top and not s]


def _grid(values, what: str, unit: str) -> tuple[float, ...]:
    v = np.asarray(values, float).reshape(-1)
    if v.size < 1 or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise InputError(f"{what} must be one or more numbers > 0 {unit}, got {list(values)}")
    if np.any(np.diff(v) <= 0):
        raise InputError(f"{what} must increase strictly, got {[float(x) for x in v]}")
    return tuple(float(x) for x in v)


def parse_grid(text: str, what: str, unit: str) -> tuple[float, ...]:
    """'0.2,0.5,1' or START:STOP:STEP (inclusive of STOP) as a grid axis."""
    from twin.core.errors import parse_number

    text = text.strip()
    if ":" in text:
        parts = [parse_number(p, what) for p in text.split(":")]
        if len(parts) != 3 or not parts[2] > 0 or not parts[1] >= parts[0]:
            raise InputError(f"{what} START:STOP:STEP needs STOP >= START and STEP > 0, got {text!r}")
        n = int(math.floor((parts[1] - parts[0]) / parts[2] + 1e-9)) + 1
        values = [round(parts[0] + i * parts[2], 10) for i in range(n)]
    else:
        values = [parse_number(p, what) for p in text.split(",") if p.strip()]
    return _grid(values, what, unit)


@dataclasses.dataclass(frozen=True)
class Envelope:
    """A design's grid: metrics[i][j] at masses_kg[i] and rpms[j]."""

    design: Design
    machine: Machine
    profile: SpinProfile
    masses_kg: tuple[float, ...]
    rpms: tuple[float, ...]
    metrics: tuple[tuple[Scored, ...], ...]  # Metrics, or a load set's LoadResult per grid point
    clearance_mm: float
    clearance_source: str = ""

    def _map(self, fn) -> np.ndarray:
        return np.array([[fn(m) for m in row] for row in self.metrics])

    @property
    def margin_N(self) -> np.ndarray:
        return self._map(lambda m: m.stepping_margin_N)

    @property
    def excursion_mm(self) -> np.ndarray:
        return self._map(excursion_mm)

    @property
    def reasons(self) -> list[list[tuple[str, ...]]]:
        return [[problems(m, self.clearance_mm) for m in row] for row in self.metrics]

    @property
    def safe(self) -> np.ndarray:
        return np.array([[not r for r in row] for row in self.reasons], bool)

    @property
    def max_safe_rpm(self) -> list[float | None]:
        return [highest_safe(self.rpms, row) for row in self.safe]

    @property
    def unsafe_below_rpm(self) -> list[list[float]]:
        return [unsafe_below(self.rpms, row) for row in self.safe]

    def as_dict(self) -> dict:
        grid = [{"unbalance_kg": mu, "rpm": r, "stepping_margin_N": m.stepping_margin_N,
                 "excursion_mm": excursion_mm(m), "status": m.status, "safe": not why, "why_not": list(why),
                 **({"walked": _moved(m, "walked")} if any("walked" in r.extra for r in runs_of(m)) else {}),
                 **({"turned": _moved(m, "turned")} if any("turned" in r.extra for r in runs_of(m)) else {})}
                for mu, row, whys in zip(self.masses_kg, self.metrics, self.reasons)
                for r, m, why in zip(self.rpms, row, whys)]
        return {"design": self.design.as_dict(), "machine": self.machine.as_dict(), "profile": self.profile.as_dict(),
                "clearance_mm": self.clearance_mm, "clearance_source": self.clearance_source,
                "unbalance_kg": list(self.masses_kg), "rpm": list(self.rpms), "max_safe_rpm": self.max_safe_rpm,
                "unsafe_below_rpm": self.unsafe_below_rpm, "grid": grid,
                "definition": "safe: run ok, stepping criteria hold (and on feet the cabinet did not walk or turn), tub "
                              "excursion <= clearance; max_safe_rpm: the largest grid speed whose run (a whole "
                              "spin-up to it) is safe (null: none is); unsafe_below_rpm: unsafe grid speeds below it"}


def envelope(twin: TwinModel, design: Design, machine: Machine | None = None, profile: SpinProfile | None = None,
             masses_kg: Sequence[float] = DEFAULT_MASSES_KG, rpms: Sequence[float] = DEFAULT_RPMS,
             clearance_mm: float | None = None, windows: Windows | None = None, options: SimOptions | None = None,
             backend=None, progress=None, on_chunk=None, require_steady: bool | None = None) -> Envelope:
    """The design's envelope over unbalance mass x top speed, in one batched evaluation.

    profile: the drive (its rpm is replaced by each grid speed; a table profile has none to
    replace). clearance_mm: None takes the model's (clearance_of). on_chunk(start, metrics): as
    twin.evaluation.local.evaluate's, over the cells mass by mass (cell i is mass i // len(rpms),
    speed i % len(rpms)). require_steady: every cell's command must be steady over the steady
    window (default: when the window is placed by default, windows None; one the caller gives is
    measured where given, as twin simulate measures it).
    backend: any evaluator; a load set's (twin.evaluation.loads.LoadSets) makes each grid point the
    worst of its cases (margin, excursion, every reason a case is unsafe), and is refused when its
    cases set the unbalance mass or the top speed the grid varies.
    """
    from twin.evaluation.local import evaluate

    machine = machine or default_machine(twin)
    profile = profile or SpinProfile()
    require_steady = windows is None if require_steady is None else require_steady
    windows = windows or Windows.for_profile(profile)  # the library's default, as the CLI's
    if profile.kind == "table":
        raise InputError("the envelope sets the top speed of a ramp or updown profile, not a table (CSV) profile")
    masses = _grid(masses_kg, "unbalance masses", "kg")
    speeds = _grid(rpms, "top speeds", "rpm")
    source = "given"
    if clearance_mm is None:
        clearance_mm, source = clearance_of(twin)
    elif not (math.isfinite(clearance_mm) and clearance_mm > 0):
        raise InputError(f"clearance must be > 0 mm, got {clearance_mm:g}")
    twin.check_design(design)
    if backend is not None:
        check_not_overridden({"unbalance_mass_kg": "the envelope's grid of unbalance masses",
                              "rpm": "the envelope's grid of top speeds"}, overrides(backend),
                             f"the evaluator ({backend.describe()})")
    machines = [machine.replace(unbalance_mass_kg=mu) for mu in masses]
    profiles = [profile.replace(rpm=r) for r in speeds]
    for p in profiles:
        windows.check(p, require_steady=require_steady)
    for m in machines:
        twin.build_spec(design, m)  # an unbalance the model cannot hold fails before any work
    got = evaluate(twin, [design] * (len(masses) * len(speeds)), [m for m in machines for _ in speeds],
                   profiles * len(masses), windows, options, progress=progress, backend=backend, on_chunk=on_chunk)
    rows = tuple(tuple(got[i * len(speeds):(i + 1) * len(speeds)]) for i in range(len(masses)))
    return Envelope(design, machine, profile, masses, speeds, rows, float(clearance_mm), source)


def format_table(env: Envelope) -> str:
    """Margin (N) and excursion (mm) per grid point; a letter marks why a point is unsafe."""
    marks = {"steps": "S", "walks": "W", "turns": "T", "clearance": "C"}
    reasons = env.reasons

    def cell(v: float, why: tuple[str, ...]) -> str:
        mark = "".join(marks.get(w, "X") for w in why)
        return (f"{v:.1f}" if math.isfinite(v) else "-") + (mark or " ")

    head = f"{'m_u kg':>7} {'max safe':>8} | " + " ".join(f"{r:>8.0f}" for r in env.rpms)
    out = [f"clearance {env.clearance_mm:g} mm ({env.clearance_source}); marks: S steps, W walks, "
           "T turns, C beyond the clearance, X run not ok"]
    for title, grid in (("stepping margin (N)", env.margin_N), ("largest tub excursion (mm)", env.excursion_mm)):
        out += ["", title, head]
        for mu, top, row, why in zip(env.masses_kg, env.max_safe_rpm, grid, reasons):
            out.append(f"{mu:>7.3g} {('-' if top is None else f'{top:.0f}'):>8} | "
                       + " ".join(f"{cell(v, w):>8}" for v, w in zip(row, why)))
    return "\n".join(out)


def heatmap(envelopes: Sequence[tuple[str, Envelope]], path, title: str | None = None) -> None:
    """A PNG: per envelope a panel of the stepping margin over unbalance x speed (diverging colours,
    zero white), unsafe points crossed, the highest safe speed as a black staircase."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from twin.core.output import atomic_write_bytes

    scale = max(float(np.nanmax(np.abs(e.margin_N))) for _, e in envelopes) or 1.0
    fig, axes = plt.subplots(1, len(envelopes), figsize=(5.2 * len(envelopes) + 0.8, 4.4), squeeze=False,
                             constrained_layout=True)
    for ax, (label, env) in zip(axes[0], envelopes):
        r, mu = np.asarray(env.rpms), np.asarray(env.masses_kg)
        mesh = ax.pcolormesh(_edges(r), _edges(mu), env.margin_N, cmap="RdBu", vmin=-scale, vmax=scale)
        rr, mm = np.meshgrid(r, mu)
        unsafe = ~env.safe
        ax.scatter(rr[unsafe], mm[unsafe], marker="x", color="k", s=18, lw=1, label="unsafe")
        xe, ye = _edges(r), _edges(mu)
        xs, ys = [], []
        for i, top in enumerate(env.max_safe_rpm):  # the right edge of each row's last safe cell
            x = xe[0] if top is None else xe[list(r).index(top) + 1]
            xs += [x, x]
            ys += [ye[i], ye[i + 1]]
        ax.plot(xs, ys, color="k", lw=2, label="highest safe speed")
        ax.set_xlabel("top speed (rpm)")
        ax.set_ylabel("unbalance mass (kg)")
        ax.set_title(label, fontsize=10)
        ax.legend(loc="lower left", fontsize=8)
    fig.colorbar(mesh, ax=axes[0].tolist(), label="stepping margin (N)")
    if title:
        fig.suptitle(title, fontsize=11)
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges around grid centres (for pcolormesh)."""
    c = np.asarray(centres, float)
    if len(c) == 1:
        return np.array([c[0] * 0.95, c[0] * 1.05])
    mid = (c[1:] + c[:-1]) / 2
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])
