"""Load sets: one design judged over several laundry cases (unbalance, masses, spin speed) at once.

A LoadSet is a list of Cases read from TOML (`[[case]]` tables). Each case overrides machine
parameters and, optionally, the top spin speed (rpm) and the ramp time constant (tau_s), and has
a weight. evaluate_loads runs every (design, case) pair in ONE batched evaluation and returns a
LoadResult per design (LoadSets does the same through any evaluator, chunk by chunk: optimize,
sweep): the per-case Metrics and the aggregate the GA ranks by (worst: the minimum fitness over
the cases; mean: their weighted mean). A design that is dead in any case
(diverged, drum off its profile, stepping) is dead.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from twin.core import machine as machine_mod
from twin.core.design import Design
from twin.core.errors import InputError, read_toml
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Windows
from twin.model.twin_model import TwinModel, default_machine, models_dir
from twin.core.profiles import SpinProfile
from twin.core.runs import Runs
from twin.evaluation.backend import Wrapper
from twin.evaluation.evaluator import Evaluator
from twin.evaluation.genes import NOT_STEADY  # noqa: F401  (where load-set users look for it)
from twin.sim.options import SimOptions

AGGREGATES = ("worst", "mean")
PROFILE_FIELDS = ("rpm", "tau_s")  # what a case may change in the spin profile
CASE_KEYS = ("name", "weight", *PROFILE_FIELDS, *machine_mod.FIELDS)
POSITIVE = ("group_mass_kg", "unbalance_mass_kg", "unbalance_radius_m", "machine_mass_kg", "motor_torque_limit_Nm",
            "rpm", "tau_s")
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*\Z")  # case names become column names (f3@light)
SHIPPED = ("loads", "loads3d")  # models/loads.toml (planar models), models/loads3d.toml (washer3d)


@dataclasses.dataclass(frozen=True)
class Case:
    """One load case: machine parameters it overrides, optional rpm / tau_s, and its weight."""

    name: str
    machine: tuple[tuple[str, float], ...] = ()  # (machine field, value) pairs
    rpm: float | None = None
    tau_s: float | None = None
    weight: float = 1.0

    def machine_for(self, base: Machine) -> Machine:
        try:
            return base.replace(**dict(self.machine))
        except InputError as e:
            raise InputError(f"load case {self.name!r}: {e}") from None

    def profile_for(self, base: SpinProfile) -> SpinProfile:
        changes = {k: getattr(self, k) for k in PROFILE_FIELDS if getattr(self, k) is not None}
        if not changes:
            return base
        if base.kind == "table":
            raise InputError(f"load case {self.name!r} sets {', '.join(changes)}, which a table (CSV) profile does "
                             "not have; use a ramp or updown profile")
        try:
            return base.replace(**changes)
        except InputError as e:
            raise InputError(f"load case {self.name!r}: {e}") from None

    def as_dict(self) -> dict:
        out = {"name": self.name, "weight": self.weight} | dict(self.machine)
        return out | {k: getattr(self, k) for k in PROFILE_FIELDS if getattr(self, k) is not None}


@dataclasses.dataclass(frozen=True)
class LoadSet:
    """The cases a design must survive, in file order; source: where they came from."""

    cases: tuple[Case, ...]
    source: str = ""

    def __post_init__(self):
        where = f"load set {self.source!r}" if self.source else "load set"
        if not self.cases:
            raise InputError(f"{where} has no case; give at least one [[case]] table")
        names = [c.name for c in self.cases]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise InputError(f"{where}: case name {twice[0]!r} is given twice")
        if not sum(c.weight for c in self.cases) > 0:
            raise InputError(f"{where}: the case weights sum to 0; give at least one weight > 0")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cases)

    @property
    def weights(self) -> tuple[float, ...]:
        return tuple(c.weight for c in self.cases)

    def __len__(self) -> int:
        return len(self.cases)

    def sets(self, field: str) -> bool:
        """Whether any case changes this profile field (rpm, tau_s)."""
        return any(getattr(c, field) is not None for c in self.cases)

    @property
    def fields(self) -> frozenset[str]:
        """Every machine field and profile field (rpm, tau_s) some case writes over the run's own."""
        return frozenset(f for c in self.cases for f, _ in c.machine) | frozenset(
            f for f in PROFILE_FIELDS if self.sets(f))

    def check_free(self, given: dict[str, str]) -> None:
        """InputError when a value the caller chose (field -> how it was given, e.g. "--set
        unbalance_mass_kg") is one some case writes over (check_not_overridden)."""
        for f in given:
            if f in self.fields:
                cases = [c.name for c in self.cases if f in dict(c.machine) or f in PROFILE_FIELDS and getattr(c, f)]
                where = f"load set {self.source!r}" if self.source else "the load set"
                which = "every case" if len(cases) == len(self.cases) else f"case {', '.join(cases)}"
                check_not_overridden({f: given[f]}, self.fields, f"{where} ({which})")

    def runs(self, machine: Machine, profile: SpinProfile) -> tuple[list[Machine], list[SpinProfile]]:
        """Each case's machine and profile, built from these bases (InputError names the case)."""
        return [c.machine_for(machine) for c in self.cases], [c.profile_for(profile) for c in self.cases]

    def check(self, twin: TwinModel, machine: Machine, profile: SpinProfile, windows: Windows,
              require_steady: bool = True) -> None:
        """InputError unless every case makes a valid machine and profile for this model and windows
        (a machine value that cannot act on the model, e.g. an axial offset on a planar one, is refused:
        twin.model.admissible). require_steady (a steady window placed by default, not one the user
        gave): each case's command must be steady over it (Windows.check)."""
        machines, profiles = self.runs(machine, profile)
        for c, m, p in zip(self.cases, machines, profiles):
            try:
                twin.build_spec(twin.design, m)  # masses the model cannot hold fail before any work
                windows.check(p, require_steady=require_steady)
            except InputError as e:
                raise InputError(f"load case {c.name!r}: {e}") from None

    def as_dict(self) -> dict:
        return {"source": self.source, "cases": [c.as_dict() for c in self.cases]}


def check_not_overridden(given: dict[str, str], fields, by: str) -> None:
    """InputError when a value the caller chose (machine or profile field -> how it was given) is one
    `by` writes over every run (fields): it would change nothing while the results still carry it.
    The one rule for such conflicts: a swept or --set machine value, --rpm or --tau under a load set's
    cases, a study's grid axis under an evaluator that overrides it (profile genes and cases likewise:
    twin.core.profile_space.check)."""
    clash = [f for f in given if f in fields]
    if clash:
        f = clash[0]
        raise InputError(f"{given[f]} sets {f}, but {by} writes its own {f} over it, so it would change nothing "
                         "while the results still carry it; drop one of them")


def _number(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(f"{what} must be a finite number, got {v!r}")
    return float(v)


def _case(i: int, table, where: str) -> Case:
    if not isinstance(table, dict):
        raise InputError(f"{where}: each [[case]] must be a table")
    name = table.get("name")
    if not isinstance(name, str) or not NAME.match(name):
        raise InputError(f"{where}: case {i + 1} needs a name of letters, digits, '_', '.' or '-', got {name!r}")
    here = f"{where}: case {name!r}"
    unknown = [k for k in table if k not in CASE_KEYS]
    if unknown:
        raise InputError(f"{here}: unknown field {unknown[0]!r}; expected name, weight, rpm, tau_s or a machine "
                         f"parameter ({', '.join(machine_mod.FIELDS)})")
    values = {k: _number(v, f"{here}: {k}") for k, v in table.items() if k != "name"}
    for k, v in values.items():
        if k in POSITIVE and not v > 0:
            raise InputError(f"{here}: {k} must be > 0, got {v:g}")
    for k in ("weight", "friction"):
        if values.get(k, 0.0) < 0:
            raise InputError(f"{here}: {k} must be >= 0, got {values[k]:g}")
    machine = tuple((f, values[f]) for f in machine_mod.FIELDS if f in values)
    return Case(name, machine, values.get("rpm"), values.get("tau_s"), values.get("weight", 1.0))


def from_dict(data: dict, source: str = "") -> LoadSet:
    """A load set from parsed TOML: {"case": [{name, weight, rpm, tau_s, machine fields...}, ...]}."""
    where = f"load set {source!r}" if source else "load set"
    unknown = [k for k in data if k not in ("case", "description")]
    if unknown:
        raise InputError(f"{where}: unknown field {unknown[0]!r}; a load set holds [[case]] tables (and a description)")
    if not isinstance(data.get("description", ""), str):
        raise InputError(f"{where}: description must be text, got {data['description']!r}")
    cases = data.get("case", [])
    if not isinstance(cases, list):
        raise InputError(f"{where}: 'case' must be an array of tables ([[case]])")
    return LoadSet(tuple(_case(i, t, where) for i, t in enumerate(cases)), source)


def resolve_path(name_or_path: str) -> Path:
    """A load-set file, or a shipped one by name (loads, loads3d)."""
    p = Path(name_or_path)
    if name_or_path in SHIPPED and not p.exists():
        return models_dir() / f"{name_or_path}.toml"
    return p


def load(name_or_path: str | Path) -> LoadSet:
    p = resolve_path(str(name_or_path))
    data = read_toml(p, "load set")
    return from_dict(data, str(p))


def check_aggregate(how: str) -> str:
    if how not in AGGREGATES:
        raise InputError(f"unknown aggregate {how!r}; expected one of {', '.join(AGGREGATES)}")
    return how


def aggregate(values: Sequence[float], weights: Sequence[float], how: str) -> float:
    """worst: the minimum; mean: the weighted mean (NaN in, NaN out)."""
    v = np.asarray(values, float)
    if how == "worst":
        return float(v.min()) if not np.isnan(v).any() else math.nan
    w = np.asarray(weights, float)
    return float(np.dot(w, v) / w.sum())


@dataclasses.dataclass(frozen=True)
class LoadResult:
    """One design over a load set: the metrics of each case and their aggregate.

    Exposes what the GA and the sweep read from a Metrics: fitness(name), status, stepping_ok,
    stepping_margin_N (the worst case's), f1 f2 f3 and spin_up_s (aggregated over the cases, as
    measured, dead or not), and extra (each case's f3 and stepping margin, keyed f3@NAME).
    """

    names: tuple[str, ...]
    weights: tuple[float, ...]
    metrics: tuple[Metrics, ...]
    how: str = "worst"

    def _dead(self, m: Metrics) -> bool:
        return not m.feasible

    @property
    def feasible(self) -> bool:
        """Feasible in every case."""
        return not self.dead_cases

    @property
    def status(self) -> str:
        """ok, or the status of the first case that is not ok."""
        return next((m.status for m in self.metrics if m.status != "ok"), "ok")

    @property
    def stepping_ok(self) -> bool:
        return all(m.stepping_ok for m in self.metrics)

    @property
    def stepping_margin_N(self) -> float:
        return aggregate([m.stepping_margin_N for m in self.metrics], self.weights, "worst")

    @property
    def dead_cases(self) -> tuple[str, ...]:
        return tuple(n for n, m in zip(self.names, self.metrics) if self._dead(m))

    def fitness(self, name: str) -> float:
        """The aggregate of the cases' fitness; 0 when the design is dead in any case."""
        if self.dead_cases:
            return 0.0
        return aggregate([m.fitness(name) for m in self.metrics], self.weights, self.how)

    def value(self, key: str) -> float:
        """The aggregate (worst: minimum) of a measure over the cases, as measured."""
        return aggregate([getattr(m, key) for m in self.metrics], self.weights, self.how)

    @property
    def f1(self) -> float:
        return self.value("f1")

    @property
    def f2(self) -> float:
        return self.value("f2")

    @property
    def f3(self) -> float:
        return self.value("f3")

    @property
    def spin_up_s(self) -> float:
        """The slowest case's spin-up time."""
        v = [m.spin_up_s for m in self.metrics]
        return float(max(v)) if not any(math.isnan(x) for x in v) else math.nan

    @property
    def extra(self) -> dict:
        out = {}
        for n, m in zip(self.names, self.metrics):
            out[f"f3@{n}"] = m.f3
            out[f"stepping_margin_N@{n}"] = m.stepping_margin_N
        return out

    def case(self, name: str) -> Metrics:
        return self.metrics[self.names.index(name)]

    def worst_case(self, fitness: str = "f3") -> str:
        """The case that limits the design: the first dead one, else the one of lowest fitness."""
        if self.dead_cases:
            return self.dead_cases[0]
        return self.names[int(np.argmin([m.fitness(fitness) for m in self.metrics]))]

    def as_dict(self) -> dict:
        return {"aggregate": self.how, "status": self.status, "stepping_ok": self.stepping_ok,
                "stepping_margin_N": self.stepping_margin_N, "f1": self.f1, "f2": self.f2, "f3": self.f3,
                "spin_up_s": self.spin_up_s, "dead_cases": list(self.dead_cases)}

    def case_list(self) -> list[dict]:
        """[{name, weight, status, metrics}] in case order (the JSON's best.cases)."""
        return [{"name": n, "weight": w, "status": m.status, "metrics": m.as_dict()}
                for n, w, m in zip(self.names, self.weights, self.metrics)]


# Columns a load-set sweep writes per design: the aggregate, then each case's f3 and margin.
SWEEP_KEYS = ("f1", "f2", "f3", "stepping_ok", "stepping_margin_N", "spin_up_s")


def sweep_extra_keys(loads: LoadSet) -> tuple[str, ...]:
    return tuple(k for n in loads.names for k in (f"f3@{n}", f"stepping_margin_N@{n}"))


def expand(loads: LoadSet, designs: Sequence[Design], machines: Sequence[Machine],
           profiles: Sequence[SpinProfile]) -> tuple[list[Design], list[Machine], list[SpinProfile]]:
    """Every (design, case) pair, design-major: each design's machine and profile overridden by each case."""
    ds, ms, ps = [], [], []
    for d, m, p in zip(designs, machines, profiles):
        cm, cp = loads.runs(m, p)
        ds += [d] * len(loads)
        ms += cm
        ps += cp
    return ds, ms, ps


def group(loads: LoadSet, metrics: Sequence[Metrics], how: str) -> list[LoadResult]:
    """Design-major per-pair metrics (as expand lays them out) back into one LoadResult per design."""
    n = len(loads)
    return [LoadResult(loads.names, loads.weights, tuple(metrics[i:i + n]), how) for i in range(0, len(metrics), n)]


def evaluate_loads(twin: TwinModel, designs: Sequence[Design], loads: LoadSet, machine: Machine | None = None,
                   profile: SpinProfile | Sequence[SpinProfile] | None = None, windows: Windows | None = None,
                   options: SimOptions | None = None, how: str = "worst", backend: Evaluator | None = None,
                   progress=None) -> list[LoadResult]:
    """Every design in every case, in ONE batched evaluation; one LoadResult per design.

    profile: one for all designs or one per design; each case then overrides its rpm / tau_s.
    machine: the base every case overrides (None: twin.model.twin_model.default_machine). backend: any evaluator.
    """
    from twin.evaluation.local import evaluate

    check_aggregate(how)
    designs = list(designs)
    runs = Runs.of(designs, machine or default_machine(twin), profile) if designs else Runs((), (), ())
    ds, ms, ps = expand(loads, runs.designs, runs.machines, runs.profiles)
    return group(loads, evaluate(twin, ds, ms, ps, windows, options, progress=progress, backend=backend), how)


class LoadSets(Wrapper):
    """The inner evaluator, with every run of a chunk run in every case of a load set (one
    evaluation of the chunk's runs x cases on the inner evaluator): one LoadResult per run.

    This is how optimize and sweep run a load set through any evaluator, local or Dask.
    """

    def __init__(self, inner: Evaluator, loads: LoadSet, how: str = "worst"):
        super().__init__(inner)
        self.loads, self.how = loads, check_aggregate(how)

    def chunk_size(self, n: int, options: SimOptions) -> int:
        return max(1, self.inner.chunk_size(n * len(self.loads), options) // len(self.loads))

    def rewrite(self, runs: Runs) -> Runs:
        return Runs(*expand(self.loads, runs.designs, runs.machines, runs.profiles))

    def overrides(self) -> frozenset[str]:
        return super().overrides() | self.loads.fields

    def run_chunks(self, twin: TwinModel, chunks: Iterable[Runs], windows: Windows, options: SimOptions):
        expanded = (Runs(*expand(self.loads, r.designs, r.machines, r.profiles)) for r in chunks)
        results = self.inner.run_chunks(twin, expanded, windows, options)
        try:
            for i, metrics in results:
                yield i, group(self.loads, metrics, self.how)
        finally:
            close = getattr(results, "close", None)
            if close:
                close()

    def describe(self) -> str:
        return f"{self.inner.describe()}, {len(self.loads)} load cases per design"
