"""Design sweeps: the paper's full grid, TOML grids, Latin hypercubes or a designs CSV, streamed to disk.

A sweep is a Plan (rows of designs and, optionally, machine parameters, each with a fixed index)
run through an evaluation backend chunk by chunk. Every finished chunk is appended to the output
and fsynced, so a sweep that is interrupted (Ctrl-C, SIGTERM, even a kill) resumes where it
stopped: rows already on disk are skipped by index, none is written twice or lost. A sidecar
file OUT.sweep.json records what the rows were computed with, so a resume with other settings is
refused instead of mixing results.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import json
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from twin import design as design_mod
from twin import machine as machine_mod
from twin import space as space_mod
from twin.backend import Backend, LocalBackend
from twin.design import Design
from twin.errors import InputError, parse_number, read_toml
from twin.machine import Machine
from twin.metrics import METRIC_KEYS, Metrics, Windows
from twin.model import TwinModel
from twin.output import atomic_write_bytes, check_writable, write_json
from twin.profiles import SpinProfile
from twin.simulation import SimOptions

DESIGN_FIELDS = design_mod.PAPER_VARIABLES  # the paper's design columns (a model may declare others)
FITNESS = ("f1", "f2", "f3")
RESULT_KEYS = (*METRIC_KEYS, "status")  # the simulate schema's metrics, then the run status


# -- the rows of a sweep ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """Rows to evaluate: index (n,) strictly increasing ints, designs (n, len(design_names)) in the
    model's variable order, and the machine parameters that vary, machine_values (n,
    len(machine_names)), written into base_machine row by row (None: the model's own machine,
    filled in by run_sweep)."""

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

    def machine_list(self, rows) -> list[Machine]:
        base = self.base_machine or Machine()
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
        h.update(json.dumps([self.machine_names, (self.base_machine or Machine()).as_dict()]).encode())
        if self.design_names != DESIGN_FIELDS:  # the paper's plans keep their earlier fingerprints
            h.update(json.dumps(list(self.design_names)).encode())
        return h.hexdigest()

    def check_machines(self) -> None:
        """Build the machine of every distinct row once, so a bad combination fails before any work."""
        if self.machine_names and len(self):
            for r in np.unique(self.machine_values, axis=0):
                (self.base_machine or Machine()).replace(**dict(zip(self.machine_names, r)))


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


def _check_values(space: space_mod.DesignSpace, axes: Sequence[MachineAxis], base_machine: Machine) -> None:
    """Every level (or interval end) must make a valid design / machine on its own."""
    for g in space.genes:
        for v in g.levels if g.discrete else (g.low, g.high):
            space.base.replace(**{g.name: v})
    for a in axes:
        for v in a.levels if a.discrete else (a.low, a.high):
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
                         f"(add n = N levels, or sample it with --lhs N)")
    _check_values(space, machine_axes, base_machine or Machine())
    mesh = np.meshgrid(*[np.asarray(lv, float) for lv in levels], indexing="ij")
    values = np.stack([m.reshape(-1) for m in mesh], axis=1)
    ng = len(space.genes)
    plan = Plan(np.arange(len(values)), _full_designs(space, values[:, :ng]), tuple(a.name for a in machine_axes),
                values[:, ng:], base_machine, label, space.base.names)
    plan.check_machines()
    return plan


def paper_grid(base_machine: Machine | None = None, base: Design | None = None) -> Plan:
    """All 8^6 = 262,144 level combinations of the paper's genes (twin.space.paper())."""
    return grid_plan(space_mod.paper(base), (), base_machine, label="paper grid")


def lhs_plan(n: int, seed: int, space: space_mod.DesignSpace | None = None,
             machine_axes: Sequence[MachineAxis] = (), base_machine: Machine | None = None) -> Plan:
    """n Latin-hypercube samples (scipy.stats.qmc, this seed) over the genes and machine axes jointly.

    Intervals are sampled uniformly; variables with levels snap to the nearest level, as
    twin.space.DesignSpace.lhs does (with no machine axes the designs are exactly space.lhs(n, seed)).
    Default space: the paper's ranges as real intervals.
    """
    from scipy.stats import qmc

    space = space or space_mod.continuous()
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"--lhs needs N >= 1, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"--seed must be an integer >= 0, got {seed!r}")
    _check_values(space, machine_axes, base_machine or Machine())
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


def _table_axis(name: str, spec, where: str) -> tuple[float, float, tuple[float, ...] | None]:
    """(low, high, levels or None) from a TOML table: levels = [...] or low/high (+ n)."""
    if not isinstance(spec, dict):
        raise InputError(f"{where}: [{name}] must be a table with levels, or low and high")
    unknown = sorted(set(spec) - {"levels", "low", "high", "n"})
    if unknown:
        raise InputError(f"{where}: [{name}] has unknown key(s) {unknown}; use levels, or low, high and n")

    def num(v, what):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{where}: [{name}] {what} must be a finite number, got {v!r}")
        return float(v)

    if "levels" in spec:
        if set(spec) != {"levels"} or not isinstance(spec["levels"], list):
            raise InputError(f"{where}: [{name}] gives either levels = [...] or low/high/n, not both")
        lv = tuple(num(v, "levels") for v in spec["levels"])
        if len(lv) < 2 or any(b <= a for a, b in zip(lv, lv[1:])):
            raise InputError(f"{where}: [{name}] levels must be 2 or more increasing numbers")
        return lv[0], lv[-1], lv
    if "low" not in spec or "high" not in spec:
        raise InputError(f"{where}: [{name}] needs levels = [...], or low and high")
    low, high = num(spec["low"], "low"), num(spec["high"], "high")
    if not low < high:
        raise InputError(f"{where}: [{name}] needs low < high, got low={low} high={high}")
    if "n" in spec:
        n = spec["n"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise InputError(f"{where}: [{name}] n must be an integer >= 2, got {n!r}")
        return low, high, tuple(float(v) for v in np.linspace(low, high, n))
    return low, high, None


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
            low, high, levels = _table_axis(key, spec, where)
            genes.append(space_mod.Gene(key, low, high, levels))
        elif name in machine_mod.FIELDS:
            if any(a.name == name for a in axes):
                raise InputError(f"{where}: machine parameter {name} is given twice")
            low, high, levels = _table_axis(key, spec, where)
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
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            lines = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read {where}: {getattr(e, 'strerror', None) or e}") from None
    except csv.Error as e:
        raise InputError(f"{where} is not valid CSV: {e}") from None
    if not lines:
        raise InputError(f"{where} is empty")
    header = [h.strip() for h in lines[0]]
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
    for lineno, cells in enumerate(lines[1:], start=2):
        if not any(c.strip() for c in cells):
            continue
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
            if mnames:
                (base_machine or Machine()).replace(**{f: values[f] for f in mnames})
        except InputError as e:
            raise InputError(f"{here}: {e}") from None
        designs.append(d.as_tuple())
        mvalues.append([values[f] for f in mnames])
    if not designs:
        raise InputError(f"{where} has no design rows")
    return Plan(np.arange(len(designs)), np.array(designs), mnames, np.array(mvalues).reshape(len(designs), -1),
                base_machine, f"designs from {p.name}", design_names)


# -- result files ------------------------------------------------------------------------------------------
def extra_metric_keys(twin: TwinModel, options: SimOptions | None = None) -> tuple[str, ...]:
    """The model's measures beyond the paper's (Metrics.extra: 3D tub rotations, a cabinet on feet),
    in their order; empty for the planar washer. Read from a simulation a few steps long."""
    from twin.metrics import extra_metrics
    from twin.simulation import simulate

    options = dataclasses.replace(options or SimOptions(), nthread=1, chunk=1, check_step="never")
    traj = simulate(twin, twin.design, twin.machine, SpinProfile(duration_s=4 * options.timestep(twin)), options)[0]
    return tuple(extra_metrics(traj, np.ones(len(traj.t), bool), stepping_ok=True))


def result_columns(plan: Plan, extra: Sequence[str] = (), keys: Sequence[str] = METRIC_KEYS) -> tuple[str, ...]:
    """index, design, varied machine parameters, the simulate schema's metrics (extra: the model's
    additional measures; keys: a load set's aggregate instead, twin.loads.SWEEP_KEYS), status."""
    return (*plan.columns, *keys, *extra, "status")


def _cell(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, str):
        return v
    return repr(float(v))  # shortest text that reads back to the same double


def _lines(plan: Plan, rows: np.ndarray, metrics: Sequence[Metrics], extra: Sequence[str],
           keys: Sequence[str] = METRIC_KEYS) -> str:
    out = []
    for r, m in zip(rows, metrics):
        cells = [str(int(plan.index[r]))] + [repr(float(v)) for v in plan.designs[r]]
        cells += [repr(float(v)) for v in plan.machine_values[r]]
        cells += [_cell(getattr(m, k)) for k in keys]
        cells += [_cell(m.extra.get(k, math.nan)) for k in extra]  # a diverged run has none: NaN
        cells.append(m.status)
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def _column_types(columns: Sequence[str]):
    import pyarrow as pa

    kinds = {"index": pa.int64(), "status": pa.string(), "stepping_ok": pa.int8()}
    return {c: kinds.get(c, pa.float64()) for c in columns}


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    import pyarrow as pa
    import pyarrow.csv as pacsv

    with path.open(newline="") as fh:
        header = next(csv.reader(fh), None)
    if not header:
        raise InputError(f"results file {str(path)!r} has no header row")
    try:
        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(column_types=_column_types(header)))
    except (pa.ArrowInvalid, pa.ArrowTypeError) as e:
        raise InputError(f"results file {str(path)!r} does not read as twin sweep results: "
                         f"{' '.join(str(e).split())}") from None
    return _columns(table)


def _columns(table) -> dict[str, np.ndarray]:
    out = {}
    for name in table.column_names:
        col = table.column(name)
        if name == "status":
            out[name] = np.array(col.to_pylist(), dtype=object)
        elif name == "stepping_ok":
            out[name] = col.to_numpy().astype(bool)
        else:
            out[name] = col.to_numpy()
    return out


def read_results(path: str | Path) -> dict[str, np.ndarray]:
    """A sweep's results (CSV or .parquet) as columns: index, design, machine, metrics, status."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"results file {str(p)!r} not found")
    if _is_parquet(p):
        import pyarrow.parquet as pq

        return _columns(pq.read_table(p))
    return _read_csv(p)


def _write_parquet(path: Path, columns: dict[str, np.ndarray]) -> None:
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {k: pa.array(list(v) if k == "status" else v) for k, v in columns.items()}
    buf = io.BytesIO()
    pq.write_table(pa.table(arrays), buf)
    atomic_write_bytes(path, buf.getvalue())


def _write_csv_sorted(path: Path, columns: dict[str, np.ndarray], names: Sequence[str]) -> None:
    lines = [",".join(names)]
    cols = [columns[n] for n in names]
    for i in range(len(cols[0])):
        lines.append(",".join(str(int(c[i])) if n == "index" else _cell(c[i]) for n, c in zip(names, cols)))
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())


def _is_parquet(p: Path) -> bool:
    return p.suffix.lower() in (".parquet", ".pq")


def _drop_partial_line(path: Path) -> bool:
    """Cut an incomplete last line (a write the process did not finish); True if one was cut."""
    size = path.stat().st_size
    if size == 0:
        return False
    with path.open("rb+") as fh:
        fh.seek(-1, os.SEEK_END)
        if fh.read(1) == b"\n":
            return False
        pos, block = size, 1 << 16
        keep = 0
        while pos > 0:
            start = max(0, pos - block)
            fh.seek(start)
            chunk = fh.read(pos - start)
            nl = chunk.rfind(b"\n")
            if nl >= 0:
                keep = start + nl + 1
                break
            pos = start
        fh.truncate(keep)
        fh.flush()
        os.fsync(fh.fileno())
    return True


@dataclasses.dataclass(frozen=True)
class SweepFiles:
    """Where a sweep writes: the rows journal (the CSV itself, or OUT.partial.csv for Parquet),
    the final output and the settings sidecar OUT.sweep.json."""

    out: Path
    journal: Path
    meta: Path

    @classmethod
    def for_output(cls, out: str | Path) -> "SweepFiles":
        p = Path(out)
        journal = p.with_name(p.name + ".partial.csv") if _is_parquet(p) else p
        return cls(p, journal, p.with_name(p.name + ".sweep.json"))


def _settings(twin: TwinModel, plan: Plan, columns: Sequence[str], profile: SpinProfile, windows: Windows,
              options: SimOptions) -> dict:
    """What the rows depend on (not where or how fast they ran: threads and chunking change nothing)."""
    prof = json.dumps(dataclasses.asdict(profile), sort_keys=True, default=str)
    return {
        "columns": list(columns),
        "rows": len(plan),
        "plan": plan.label,
        "plan_sha256": plan.fingerprint(),
        "model_sha256": hashlib.sha256(twin.xml.encode()).hexdigest(),
        "profile": profile.as_dict(),
        "profile_sha256": hashlib.sha256(prof.encode()).hexdigest(),
        "windows": windows.as_dict(),
        "integrator": _integration(twin, options),
    }


def _integration(twin: TwinModel, options: SimOptions) -> dict:
    d = options.describe(twin)
    out = {"name": d["name"], "timestep_s": d["timestep_s"], "gravity": d["gravity"]}
    if options.check_step != "auto":
        out["check_step"] = options.check_step
    return out


def check_plan(twin: TwinModel, plan: Plan) -> None:
    """InputError unless the plan's design columns are the model's variables, with physical values."""
    if plan.design_names != twin.variable_names:
        raise InputError(f"the sweep's design columns ({', '.join(plan.design_names)}) are not the model's variables "
                         f"({', '.join(twin.variable_names)})")
    for j, name in enumerate(plan.design_names):
        for value in np.unique(plan.designs[:, j]):
            twin.check_design(twin.design.replace(**{name: float(value)}))


_CHECKED = ("columns", "plan_sha256", "model_sha256", "profile_sha256", "windows", "integrator", "loads")


def _check_settings(files: SweepFiles, settings: dict) -> None:
    try:
        old = json.loads(files.meta.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"cannot read {str(files.meta)!r} ({e}); use --overwrite to start the sweep again") from None
    differ = [k for k in _CHECKED if old.get(k) != json.loads(json.dumps(settings.get(k)))]
    if differ:
        what = ", ".join(k.replace("_sha256", "") for k in differ)
        raise InputError(f"{str(files.out)!r} holds a sweep with a different {what}; use another --out, "
                         f"or --overwrite to replace it")


def _done_rows(files: SweepFiles, plan: Plan, want: Sequence[str]) -> tuple[dict[str, np.ndarray] | None, np.ndarray]:
    """Rows already on disk (checked against the plan) and their positions in the plan."""
    source = files.journal if files.journal.exists() else files.out if files.out.exists() else None
    if source is None:
        return None, np.zeros(0, np.int64)
    if source == files.journal and _drop_partial_line(source):
        print(f"twin sweep: {str(source)!r}: dropped an incomplete last line (an interrupted write)", file=sys.stderr)
    if source.stat().st_size == 0:
        return None, np.zeros(0, np.int64)
    cols = read_results(source)
    if list(cols) != list(want):
        raise InputError(f"{str(source)!r} has columns {list(cols)}, not those of this sweep; use --overwrite")
    idx = cols["index"]
    pos = np.searchsorted(plan.index, idx)
    ok = (pos < len(plan)) & (plan.index[np.minimum(pos, len(plan) - 1)] == idx) if len(plan) else pos < 0
    if not np.all(ok):
        raise InputError(f"{str(source)!r} has row index {int(idx[~ok][0])}, which this sweep does not have")
    if len(np.unique(idx)) != len(idx):
        raise InputError(f"{str(source)!r} holds a row index twice; it was not written by one twin sweep")
    stored = np.column_stack([cols[f] for f in plan.design_names])
    if not np.array_equal(stored, plan.designs[pos]):
        raise InputError(f"{str(source)!r} holds other designs than this sweep at the same indices; use --overwrite")
    for j, name in enumerate(plan.machine_names):
        if not np.array_equal(cols[name], plan.machine_values[pos, j]):
            raise InputError(f"{str(source)!r} holds other {name} values than this sweep; use --overwrite")
    return cols, pos


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """Columns of every row of the plan, in index order; evaluated: rows computed by this call."""

    columns: dict[str, np.ndarray]
    evaluated: int
    resumed: int
    out: Path | None = None

    def __len__(self) -> int:
        return len(self.columns["index"])

    def feasible(self) -> np.ndarray:
        return (self.columns["status"] == "ok") & self.columns["stepping_ok"]


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during a sweep; done rows are on disk (done of total)."""

    def __init__(self, done: int, total: int, out: Path | None):
        super().__init__(f"{done} of {total} designs done")
        self.done, self.total, self.out = done, total, out


def _dtype(column: str):
    return object if column == "status" else bool if column == "stepping_ok" else np.int64 if column == "index" \
        else float


def _append_columns(cols: dict[str, list], plan: Plan, rows: np.ndarray, metrics: Sequence[Metrics],
                    extra: Sequence[str], keys: Sequence[str] = METRIC_KEYS) -> None:
    cols["index"].append(plan.index[rows])
    for j, f in enumerate(plan.design_names):
        cols[f].append(plan.designs[rows, j])
    for j, n in enumerate(plan.machine_names):
        cols[n].append(plan.machine_values[rows, j])
    for k in (*keys, "status"):
        cols[k].append(np.array([getattr(m, k) for m in metrics], dtype=_dtype(k)))
    for k in extra:
        cols[k].append(np.array([float(m.extra.get(k, math.nan)) for m in metrics]))


@contextlib.contextmanager
def _sigterm_as_interrupt():
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_sweep(twin: TwinModel, plan: Plan, out: str | Path | None = None, *, backend: Backend | None = None,
              profile: SpinProfile | None = None, windows: Windows | None = None, options: SimOptions | None = None,
              progress: bool | Callable[[int], None] = False, overwrite: bool = False,
              loads=None, aggregate: str = "worst") -> SweepResult:
    """Evaluate every row of the plan on the backend (default: local), streaming rows to out.

    out: a .csv (rows appended and fsynced per chunk) or .parquet (rows journalled to
    OUT.partial.csv, converted when the sweep completes). An existing out of the same sweep is
    resumed: its rows are kept and only missing indices run. overwrite: start again instead.
    progress: True for a tqdm bar on stderr (rate, ETA), or a callable(n) after each chunk.
    Ctrl-C / SIGTERM raise SweepInterrupted after the finished chunks are safely on disk.
    loads: a twin.loads.LoadSet: every row runs every case (one evaluation per chunk) and the row
    holds the aggregate (twin.loads.SWEEP_KEYS, by `aggregate`) and each case's f3 and margin.
    """
    backend = backend or LocalBackend()
    profile = profile or SpinProfile()
    windows = windows or Windows()
    windows.check(profile)
    options = options or SimOptions()
    if plan.base_machine is None:
        plan = dataclasses.replace(plan, base_machine=twin.machine)
    plan.check_machines()
    check_plan(twin, plan)
    files = SweepFiles.for_output(out) if out is not None else None
    if loads is not None:
        from twin import loads as loads_mod

        loads.check(twin, plan.base_machine, profile, windows)
        backend = loads_mod.LoadBackend(backend, loads, aggregate)
        keys, extra = loads_mod.SWEEP_KEYS, loads_mod.sweep_extra_keys(loads)
    else:
        keys, extra = METRIC_KEYS, extra_metric_keys(twin, options)
    names = result_columns(plan, extra, keys)
    settings = _settings(twin, plan, names, profile, windows, options) if files else None
    if settings is not None and loads is not None:
        settings["loads"] = loads.as_dict() | {"aggregate": aggregate}
    done_cols, done_pos = None, np.zeros(0, np.int64)
    if files:
        check_writable(files.out, "--out")
        if overwrite:
            for f in (files.journal, files.out, files.meta):
                f.unlink(missing_ok=True)
        if files.meta.exists():
            _check_settings(files, settings)
        elif files.journal.exists() or files.out.exists():
            raise InputError(f"{str(files.out)!r} exists but was not started by twin sweep (no "
                             f"{files.meta.name}); use another --out, or --overwrite to replace it")
        done_cols, done_pos = _done_rows(files, plan, names)
        if not files.meta.exists():
            write_json(files.meta, settings)
    todo = np.setdiff1d(np.arange(len(plan)), done_pos)
    new_cols = {c: [] for c in names}
    size = backend.chunk_size(len(todo), options)
    in_flight: dict[int, np.ndarray] = {}

    def chunks():
        for n, s in enumerate(range(0, len(todo), size)):
            rows = todo[s:s + size]
            in_flight[n] = rows
            yield plan.design_list(rows), plan.machine_list(rows), profile

    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=len(plan), initial=len(done_pos), unit="design", desc="sweep", file=sys.stderr,
                   dynamic_ncols=True, smoothing=0.05, mininterval=0.5)
    done = len(done_pos)
    journal = None
    try:
        with _sigterm_as_interrupt():
            if files and len(todo):
                fresh = not files.journal.exists() or files.journal.stat().st_size == 0
                journal = files.journal.open("a", newline="")
                if fresh:
                    journal.write(",".join(names) + "\n")
                    journal.flush()
                    os.fsync(journal.fileno())
            with contextlib.closing(backend.run_chunks(twin, chunks(), windows, options)) as results:
                for n, metrics in results:
                    rows = in_flight.pop(n)
                    if journal is not None:
                        journal.write(_lines(plan, rows, metrics, extra, keys))
                        journal.flush()
                        os.fsync(journal.fileno())
                    _append_columns(new_cols, plan, rows, metrics, extra, keys)
                    done += len(rows)
                    if bar is not None:
                        bar.update(len(rows))
                    elif callable(progress):
                        progress(len(rows))
    except KeyboardInterrupt:
        raise SweepInterrupted(done, len(plan), files.out if files else None) from None
    finally:
        if journal is not None:
            journal.close()
        if bar is not None:
            bar.close()
    columns = _merge(plan, done_cols, new_cols)
    if files:
        _finish(files, names, columns)
    return SweepResult(columns, evaluated=len(todo), resumed=len(done_pos), out=files.out if files else None)


def _merge(plan: Plan, old: dict[str, np.ndarray] | None, new: dict[str, list]) -> dict[str, np.ndarray]:
    cols = {}
    for c, parts in new.items():
        arrays = ([old[c]] if old is not None else []) + parts
        cols[c] = np.concatenate(arrays).astype(_dtype(c)) if arrays else np.zeros(0, _dtype(c))
    order = np.argsort(cols["index"], kind="stable")
    cols = {c: v[order] for c, v in cols.items()}
    if not np.array_equal(cols["index"], plan.index):
        raise RuntimeError("sweep rows do not cover the plan exactly")  # a bug, not a user mistake
    return cols


def _finish(files: SweepFiles, names: Sequence[str], columns: dict[str, np.ndarray]) -> None:
    """Leave the output complete and in index order (Dask finishes chunks out of order)."""
    if _is_parquet(files.out):
        if files.journal.exists():
            _write_parquet(files.out, columns)
            files.journal.unlink()
        return
    on_disk = read_results(files.journal)["index"]
    if not np.array_equal(on_disk, columns["index"]):
        _write_csv_sorted(files.out, columns, names)


# -- picking the best --------------------------------------------------------------------------------------
def top(columns: dict[str, np.ndarray], fitness: str, n: int) -> np.ndarray:
    """Positions of the n feasible rows (status ok, stepping passes) with the highest fitness."""
    if fitness not in FITNESS:
        raise InputError(f"unknown fitness {fitness!r}; expected one of {', '.join(FITNESS)}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"--top needs N >= 1, got {n!r}")
    feasible = np.flatnonzero((columns["status"] == "ok") & columns["stepping_ok"])
    order = np.argsort(-columns[fitness][feasible], kind="stable")  # ties: lower index first
    return feasible[order[:n]]
