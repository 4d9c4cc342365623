"""A sweep's result files: the columns, the CSV journal and Parquet output, reading them back, and
picking the best rows."""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from twin.core.errors import InputError
from twin.core.metrics import FLAG_KEYS, METRIC_KEYS, STATUSES, Metrics, feasible
from twin.core.output import atomic_write_bytes
from twin.core.profiles import SpinProfile
from twin.model.twin_model import TwinModel
from twin.sim.simulation import SimOptions
from twin.studies.sweep.plan import FITNESS, Plan


# -- result files ------------------------------------------------------------------------------------------
def extra_metric_keys(twin: TwinModel, options: SimOptions | None = None) -> tuple[str, ...]:
    """The model's measures beyond the paper's (Metrics.extra: 3D tub rotations, a cabinet on feet),
    in their order; empty for the planar washer. Read from a simulation a few steps long (on the runner
    itself: the probe is no run of the user's, so the front door's checks of a run do not apply)."""
    from twin.core.metrics import extra_metrics
    from twin.sim.simulation import runner_for

    options = dataclasses.replace(options or SimOptions(), nthread=1, chunk=1, check_step="never")
    probe = SpinProfile(duration_s=4 * options.timestep(twin))
    traj = runner_for(twin, options)(twin, [twin.design], [twin.machine], [probe], options)[0]
    return tuple(extra_metrics(traj, np.ones(len(traj.t), bool), stepping_ok=True))


def result_columns(plan: Plan, extra: Sequence[str] = (), keys: Sequence[str] = METRIC_KEYS) -> tuple[str, ...]:
    """index, design, varied machine parameters, the simulate schema's metrics (extra: the model's
    additional measures; keys: a load set's aggregate instead, twin.evaluation.loads.SWEEP_KEYS), status."""
    return (*plan.columns, *keys, *extra, "status")


def _cell(v, flag: bool = False) -> str:
    """One value as the journal writes it: a yes/no measure (flag: read back as 1.0 / 0.0, NaN for a
    run without it) as 1 or 0, a number as the shortest text that reads back to the same double."""
    if isinstance(v, (bool, np.bool_)) or (flag and not math.isnan(float(v))):
        return "1" if v else "0"
    if isinstance(v, str):
        return v
    return repr(float(v))


def csv_lines(plan: Plan, rows: np.ndarray, metrics: Sequence[Metrics], extra: Sequence[str],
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

    try:
        with path.open(newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), None)
    except (UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"results file {str(path)!r} does not read as twin sweep results: "
                         f"{' '.join(str(e).split())}") from None
    if not header:
        raise InputError(f"results file {str(path)!r} has no header row")
    if len(set(header)) != len(header):
        raise InputError(f"results file {str(path)!r} names a column twice; it was not written by twin sweep")
    try:
        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(column_types=_column_types(header)))
    except (pa.ArrowInvalid, pa.ArrowTypeError) as e:
        raise InputError(f"results file {str(path)!r} does not read as twin sweep results: "
                         f"{' '.join(str(e).split())}") from None
    return _columns(table, path)


def _columns(table, path: Path) -> dict[str, np.ndarray]:
    """The table's columns, checked against what twin sweep writes (a schema, not a guess): an
    integer index, a status twin knows, 0/1 for stepping_ok (and 0/1/NaN for the yes/no measures),
    numbers everywhere else; InputError naming the first column that is not."""
    import pyarrow as pa

    def bad(name: str, what: str):
        return InputError(f"results file {str(path)!r}: column {name!r} {what}; it was not written by twin sweep")

    if len(set(table.column_names)) != len(table.column_names):
        raise bad(next(n for n in table.column_names if table.column_names.count(n) > 1), "appears twice")
    out = {}
    for name in table.column_names:
        col = table.column(name)
        kind = col.type
        if name == "status":
            if not pa.types.is_string(kind) and not pa.types.is_large_string(kind) and len(col):
                raise bad(name, f"holds {kind}, not text")
            values = col.to_pylist()
            unknown = sorted({v for v in values if v not in STATUSES}, key=str)
            if unknown:
                raise bad(name, f"holds {unknown[0]!r}, not a status ({', '.join(STATUSES)})")
            out[name] = np.array(values, dtype=object)
            continue
        if not (pa.types.is_integer(kind) or pa.types.is_floating(kind) or pa.types.is_boolean(kind)
                or pa.types.is_null(kind)):
            raise bad(name, f"holds {kind}, not numbers")
        values = col.to_numpy(zero_copy_only=False)
        if name == "index":
            if not (pa.types.is_integer(kind) or pa.types.is_null(kind)):
                raise bad(name, f"holds {kind}, not whole numbers")
            out[name] = values.astype(np.int64)
        elif name == "stepping_ok":
            if not np.all((values == 0) | (values == 1)):
                raise bad(name, "holds values other than 0 and 1")
            out[name] = values.astype(bool)
        else:
            values = values.astype(float)
            if name in FLAG_KEYS and not np.all((values == 0) | (values == 1) | np.isnan(values)):
                raise bad(name, "holds values other than 0, 1 and nan")
            out[name] = values
    return out


def read_results(path: str | Path) -> dict[str, np.ndarray]:
    """A sweep's results (CSV or .parquet) as columns: index, design, machine, metrics, status."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"results file {str(p)!r} not found")
    if is_parquet(p):
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(p)
        except (pa.ArrowInvalid, pa.ArrowTypeError, OSError) as e:
            raise InputError(f"results file {str(p)!r} does not read as Parquet: {' '.join(str(e).split())}") from None
        return _columns(table, p)
    return _read_csv(p)


def write_parquet(path: Path, columns: dict[str, np.ndarray]) -> None:
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {k: pa.array(list(v) if k == "status" else v) for k, v in columns.items()}
    buf = io.BytesIO()
    pq.write_table(pa.table(arrays), buf)
    atomic_write_bytes(path, buf.getvalue())


def write_csv_sorted(path: Path, columns: dict[str, np.ndarray], names: Sequence[str]) -> None:
    lines = [",".join(names)]
    cols = [columns[n] for n in names]
    for i in range(len(cols[0])):
        lines.append(",".join(str(int(c[i])) if n == "index" else _cell(c[i], n in FLAG_KEYS)
                              for n, c in zip(names, cols)))
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())


def is_parquet(p: Path) -> bool:
    return p.suffix.lower() in (".parquet", ".pq")


def drop_partial_line(path: Path) -> bool:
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
        journal = p.with_name(p.name + ".partial.csv") if is_parquet(p) else p
        return cls(p, journal, p.with_name(p.name + ".sweep.json"))


# -- picking the best --------------------------------------------------------------------------------------
def top(columns: dict[str, np.ndarray], fitness: str, n: int) -> np.ndarray:
    """Positions of the n feasible rows (status ok, stepping passes) with the highest fitness."""
    if fitness not in FITNESS:
        raise InputError(f"unknown fitness {fitness!r}; expected one of {', '.join(FITNESS)}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"the number of rows must be >= 1, got {n!r}")
    live = np.flatnonzero(feasible(columns["status"], columns["stepping_ok"]))
    order = np.argsort(-columns[fitness][live], kind="stable")  # ties: lower index first
    return live[order[:n]]
