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
from twin.core.metrics import METRIC_KEYS, Metrics, feasible
from twin.core.output import atomic_write_bytes
from twin.core.profiles import SpinProfile
from twin.model.twin_model import TwinModel
from twin.sim.simulation import SimOptions
from twin.studies.sweep.plan import FITNESS, Plan


# -- result files ------------------------------------------------------------------------------------------
def extra_metric_keys(twin: TwinModel, options: SimOptions | None = None) -> tuple[str, ...]:
    """The model's measures beyond the paper's (Metrics.extra: 3D tub rotations, a cabinet on feet),
    in their order; empty for the planar washer. Read from a simulation a few steps long."""
    from twin.core.metrics import extra_metrics
    from twin.sim.simulation import simulate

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
    if is_parquet(p):
        import pyarrow.parquet as pq

        return _columns(pq.read_table(p))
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
        lines.append(",".join(str(int(c[i])) if n == "index" else _cell(c[i]) for n, c in zip(names, cols)))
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
