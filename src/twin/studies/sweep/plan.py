"""The rows of a sweep: the paper's full grid, TOML grids, Latin hypercubes or a designs CSV, each
row with a fixed index, designs and optionally machine parameters."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from twin.core import design as design_mod, machine as machine_mod, space as space_mod
from twin.core.design import Design
from twin.core.csvfile import read_rows
from twin.core.errors import InputError, parse_number, read_toml
from twin.core.machine import Machine
from twin.core.metrics import FITNESS, METRIC_KEYS
from twin.model.twin_model import TwinModel


DESIGN_FIELDS = design_mod.PAPER_VARIABLES  # the paper's design columns (a model may declare others)
RESULT_KEYS = (*METRIC_KEYS, "status")  # the simulate schema's metrics, then the run status


# -- the rows of a sweep ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """Rows to evaluate: index (n,) strictly increasing ints, designs (n, len(design_names)) in the
    model's variable order, and the machine parameters that vary, machine_values (n,
    len(machine_names)), written into base_machine row by row (None: the model's default machine,
    twin.model.twin_model.default_machine, filled in by run_sweep; until then the rows' machines are
    not known, and a combination of values is checked there, before any row runs)."""

    index: np.ndarray
    designs: np.ndarray
    machine_names: tuple[str, ...] = ()
    machine_values: np.ndarray | None = None
    base_machine: Machine | None = None
    label: str = ""
    design_names: tuple[str, ...] = DESIGN_FIELDS

    def __post_init__(self):
        index = np.asarray(self.index, dtype=np.int64).reshape(-1)
        object.__setattr__(self, "design_names", tuple(self.design_names))
        designs = np.asarray(self.designs, dtype=float).reshape(-1, len(self.design_names))
        values = np.zeros((len(index), 0)) if self.machine_values is None else np.asarray(self.machine_values, float)
        values = values.reshape(len(index), len(self.machine_names))
        if len(designs) != len(index):
            raise InputError(f"plan has {len(index)} indices for {len(designs)} designs")
        if len(index) and (index[0] < 0 or np.any(np.diff(index) <= 0)):
            raise InputError("plan indices must be non-negative and strictly increasing")
        unknown = [n for n in self.machine_names if n not in machine_mod.FIELDS]
        if unknown or len(set(self.machine_names)) != len(self.machine_names):
            raise InputError(f"plan machine columns must be distinct machine parameters, got {self.machine_names}")
        for name, a in (("index", index), ("designs", designs), ("machine_values", values)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return len(self.index)

    @property
    def columns(self) -> tuple[str, ...]:
        return ("index", *self.design_names, *self.machine_names)

    def design_list(self, rows) -> list[Design]:
        return [Design.of(self.design_names, r) for r in self.designs[rows]]

    def _base(self) -> Machine:
        if self.base_machine is None:
            raise InputError("the plan has no base machine yet: give it one (base_machine), or let run_sweep fill in the "
                             "model's default machine")
        return self.base_machine

    def machine_list(self, rows) -> list[Machine]:
        base = self._base()
        if not self.machine_names:
            return [base] * len(self.designs[rows])
        return [base.replace(**dict(zip(self.machine_names, r))) for r in self.machine_values[rows]]

    def subset(self, rows) -> "Plan":
        """The rows at these positions (sorted), keeping their indices: a piece of a bigger sweep."""
        rows = np.unique(np.asarray(rows, dtype=np.int64))
        return Plan(self.index[rows], self.designs[rows], self.machine_names,
                    self.machine_values[rows], self.base_machine, f"{self.label} (subset of {len(rows)})",
                    self.design_names)

    def fingerprint(self) -> str:
        """Hash of every row and the base machine: two plans with the same hash compute the same rows."""
        h = hashlib.sha256()
        for a in (self.index, self.designs, self.machine_values):
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(json.dumps([self.machine_names, self._base().as_dict()]).encode())
        if self.design_names != DESIGN_FIELDS:  # the paper's plans keep their earlier fingerprints
            h.update(json.dumps(list(self.design_names)).encode())
        return h.hexdigest()

    def check_machines(self) -> None:
        """Build the machine of every distinct row once, so a bad combination fails before any work
        (with no base machine yet, run_sweep does it once it has filled one in)."""
        if self.machine_names and len(self) and self.base_machine is not None:
            for r in np.unique(self.machine_values, axis=0):
                self.base_machine.replace(**dict(zip(self.machine_names, r)))


@dataclasses.dataclass(frozen=True)
class MachineAxis:
    """A machine parameter a sweep varies: levels, or a continuous [low, high] for --lhs."""

    name: str
    low: float
    high: float
    levels: tuple[float, ...] | None = None

    @property
    def discrete(self) -> bool:
        return self.levels is not None


def _full_designs(space: space_mod.DesignSpace, values: np.ndarray) -> np.ndarray:
    """(n, nvariable) designs: the space's base with the gene columns written in."""
    out = np.tile(np.array(space.base.as_tuple()), (len(values), 1))
    for j, g in enumerate(space.genes):
        out[:, space.base.names.index(g.name)] = values[:, j]
    return out


def _check_values(space: space_mod.DesignSpace, axes: Sequence[MachineAxis], base_machine: Machine | None) -> None:
    """Every level (or interval end) must make a valid design / machine on its own (a machine value only
    once the base machine is known)."""
    for g in space.genes:
        for v in g.levels if g.discrete else (g.low, g.high):
            space.base.replace(**{g.name: v})
    for a in axes:
        for v in a.levels if a.discrete else (a.low, a.high):
            if base_machine is not None:
                base_machine.replace(**{a.name: v})


def grid_plan(space: space_mod.DesignSpace, machine_axes: Sequence[MachineAxis] = (),
              base_machine: Machine | None = None, label: str = "grid") -> Plan:
    """Every level combination, in itertools.product order: genes in the model's variable order (the
    first varies slowest), then the machine axes (fastest)."""
    names = [g.name for g in space.genes] + [a.name for a in machine_axes]
    levels = [g.levels for g in space.genes] + [a.levels for a in machine_axes]
    loose = [n for n, lv in zip(names, levels) if lv is None]
    if loose:
        raise InputError(f"a grid needs levels for every variable; {', '.join(loose)} only has low/high "
                         f"(add n = N levels, or sample it with `lhs=N`)")
    _check_values(space, machine_axes, base_machine)
    mesh = np.meshgrid(*[np.asarray(lv, float) for lv in levels], indexing="ij")
    values = np.stack([m.reshape(-1) for m in mesh], axis=1)
    ng = len(space.genes)
    plan = Plan(np.arange(len(values)), _full_designs(space, values[:, :ng]), tuple(a.name for a in machine_axes),
                values[:, ng:], base_machine, label, space.base.names)
    plan.check_machines()
    return plan


def paper_grid(base_machine: Machine | None = None, base: Design | None = None) -> Plan:
    """All 8^6 = 262,144 level combinations of the paper's genes (twin.core.space.paper())."""
    return grid_plan(space_mod.paper(base), (), base_machine, label="paper grid")


def lhs_plan(n: int, seed: int, space: space_mod.DesignSpace | None = None,
             machine_axes: Sequence[MachineAxis] = (), base_machine: Machine | None = None) -> Plan:
    """n Latin-hypercube samples (scipy.stats.qmc, this seed) over the genes and machine axes jointly.

    Intervals are sampled uniformly; variables with levels snap to the nearest level, as
    twin.core.space.DesignSpace.lhs does (with no machine axes the designs are exactly space.lhs(n, seed)).
    Default space: the paper's ranges as real intervals.
    """
    from scipy.stats import qmc

    space = space or space_mod.continuous()
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"a Latin hypercube needs N >= 1 samples, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"`seed` must be an integer >= 0, got {seed!r}")
    _check_values(space, machine_axes, base_machine)
    axes = list(space.genes) + list(machine_axes)
    u = qmc.LatinHypercube(d=len(axes), seed=seed).random(n)  # seed=, as space.DesignSpace.lhs
    lo = np.array([a.low for a in axes])
    hi = np.array([a.high for a in axes])
    x = lo + u * (hi - lo)
    for j, a in enumerate(axes):
        if a.discrete:
            lv = np.asarray(a.levels)
            x[:, j] = lv[np.abs(x[:, j, None] - lv[None, :]).argmin(axis=1)]
    ng = len(space.genes)
    plan = Plan(np.arange(n), _full_designs(space, x[:, :ng]), tuple(a.name for a in machine_axes), x[:, ng:],
                base_machine, f"Latin hypercube of {n} (seed {seed})", space.base.names)
    plan.check_machines()
    return plan


def load_sweep_space(path: str | Path, base: Design | None = None
                     ) -> tuple[space_mod.DesignSpace, tuple[MachineAxis, ...]]:
    """A sweep file (TOML): one table per design gene, exactly as `twin optimize --space FILE`
    reads them, plus tables for machine parameters (machine.FIELDS or their --set aliases):

        [k]
        levels = [5000, 6250, 7500]
        [c]
        low = 150
        high = 400
        n = 6
        [unbalance_angle_rad]       # robustness: the same designs at 8 unbalance positions
        low = 0.0
        high = 5.497787143782138
        n = 8

    Genes not listed stay at base; an interval without n is for --lhs only.
    """
    p = Path(path)
    where = f"sweep file {str(p)!r}"
    data = read_toml(p, "sweep file")
    base = base or design_mod.PRESETS["paper"]
    genes, axes = [], []
    for key, spec in data.items():
        name = machine_mod.ALIASES.get(key, key)
        if key in base.names:
            low, high, levels = space_mod.read_axis(key, spec, where)
            genes.append(space_mod.Gene(key, low, high, levels))
        elif name in machine_mod.FIELDS:
            if any(a.name == name for a in axes):
                raise InputError(f"{where}: machine parameter {name} is given twice")
            low, high, levels = space_mod.read_axis(key, spec, where)
            axes.append(MachineAxis(name, low, high, levels))
        else:
            raise InputError(f"{where}: unknown variable {key!r}; expected design genes {', '.join(base.names)} "
                             f"or machine parameters {', '.join(machine_mod.FIELDS)}")
    if not genes and not axes:
        raise InputError(f"{where} declares no variable")
    genes.sort(key=lambda g: base.names.index(g.name))
    axes.sort(key=lambda a: machine_mod.FIELDS.index(a.name))
    return space_mod.DesignSpace(tuple(genes), base, p.stem), tuple(axes)


def read_designs_csv(path: str | Path, base_machine: Machine | None = None, twin: TwinModel | None = None) -> Plan:
    """Designs from a CSV whose header names the model's variables (the paper's k, c, xs, zs, xd,
    zd without a model; SI units), and optionally machine parameters (machine.FIELDS or aliases)
    that vary per row. Row indices count data rows from 0. A missing column or a bad value
    (non-physical for the model's targets too, given the model) raises InputError naming the row
    and its line."""
    design_names = twin.variable_names if twin is not None else DESIGN_FIELDS
    p = Path(path)
    where = f"designs CSV {str(p)!r}"
    header, lines = read_rows(p, where, skip_blank=True)
    canon = [machine_mod.ALIASES.get(h, h) for h in header]
    missing = [f for f in design_names if f not in canon]
    unknown = [h for h, c in zip(header, canon) if c not in design_names and c not in machine_mod.FIELDS]
    if missing or unknown:
        raise InputError(f"{where}: " + "; ".join(
            ([f"missing column(s) {', '.join(missing)}"] if missing else [])
            + ([f"unknown column(s) {', '.join(unknown)}"] if unknown else []))
            + f" (needs the model's variables {', '.join(design_names)}, optionally machine parameters "
              f"{', '.join(machine_mod.FIELDS)})")
    if len(set(canon)) != len(canon):
        raise InputError(f"{where}: a column appears twice in the header {header}")
    mnames = tuple(f for f in machine_mod.FIELDS if f in canon)
    designs, mvalues = [], []
    for lineno, cells in lines:
        row = len(designs)
        here = f"{where} row {row} (line {lineno})"
        if len(cells) != len(header):
            raise InputError(f"{here}: {len(cells)} values for {len(header)} columns")
        values = {}
        for name, cell in zip(canon, cells):
            values[name] = parse_number(cell, f"{here}: {name}")
        try:
            d = Design({f: values[f] for f in design_names})
            if twin is not None:
                twin.check_design(d)
            if mnames and base_machine is not None:
                base_machine.replace(**{f: values[f] for f in mnames})
        except InputError as e:
            raise InputError(f"{here}: {e}") from None
        designs.append(d.as_tuple())
        mvalues.append([values[f] for f in mnames])
    if not designs:
        raise InputError(f"{where} has no design rows")
    return Plan(np.arange(len(designs)), np.array(designs), mnames, np.array(mvalues).reshape(len(designs), -1),
                base_machine, f"designs from {p.name}", design_names)
