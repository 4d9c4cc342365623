"""Running a sweep, streamed to disk and resumable.

A sweep is a Plan (rows of designs and, optionally, machine parameters, each with a fixed index)
run through an evaluation backend chunk by chunk. Every finished chunk is appended to the output
and fsynced, so a sweep that is interrupted (Ctrl-C, SIGTERM, even a kill) resumes where it
stopped: rows already on disk are skipped by index, none is written twice or lost. A sidecar
file OUT.sweep.json records what the rows were computed with, so a resume with other settings is
refused instead of mixing results.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
import os
import stat
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from twin.core.errors import InputError
from twin.core.interrupt import sigterm_as_interrupt
from twin.core.metrics import METRIC_KEYS, Metrics, Windows, feasible
from twin.core.output import check_writable, open_in_place, rename_target, write_json
from twin.core import profile_space
from twin.core.profiles import SpinProfile
from twin.core.runs import Runs
from twin.evaluation.backend import LocalBackend, overrides
from twin.evaluation.loads import check_not_overridden
from twin.evaluation.evaluator import Evaluator
from twin.evaluation.genes import ProfileGenes, Steady
from twin.core.design import Design
from twin.model import admissible
from twin.model.twin_model import TwinModel, default_machine
from twin.sim.runnable import check_laws
from twin.sim.simulation import SimOptions
from twin.studies.sweep.plan import Plan
from twin.studies.sweep.results import (SweepFiles, drop_partial_line, is_parquet, csv_lines, write_csv_sorted,
    write_parquet, extra_metric_keys, read_results, result_columns)


def _settings(twin: TwinModel, plan: Plan, columns: Sequence[str], profile: SpinProfile, windows: Windows,
              options: SimOptions) -> dict:
    """What the rows depend on, not where or how fast they ran: threads and chunking change nothing (on a
    model whose batched designs share a constraint solver, within its tolerance: docs/usage.md#determinism)."""
    prof = json.dumps(dataclasses.asdict(profile), sort_keys=True, default=str)
    return {
        "columns": list(columns),
        "rows": len(plan),
        "plan": plan.label,
        "plan_sha256": plan.fingerprint(),
        "model_sha256": _model_sha256(twin),
        "profile": profile.as_dict(),
        "profile_sha256": hashlib.sha256(prof.encode()).hexdigest(),
        "windows": windows.as_dict(),
        "integrator": _integration(twin, options),
    }


def _model_sha256(twin: TwinModel) -> str:
    """The model's whole content: its MJCF and every file it refers to (an <include>d file changed is a
    different model)."""
    h = hashlib.sha256(twin.xml.encode())
    for name, data in twin.files.includes + twin.files.assets:
        h.update(b"\0" + name.encode() + b"\0" + data)
    return h.hexdigest()


def _integration(twin: TwinModel, options: SimOptions) -> dict:
    d = options.describe(twin)
    out = {"name": d["name"], "timestep_s": d["timestep_s"], "gravity": d["gravity"]}
    if options.check_step != "auto":
        out["check_step"] = options.check_step
    return out


def check_plan(twin: TwinModel, plan: Plan, profile: SpinProfile | None = None, options: SimOptions | None = None,
               loads=None) -> None:
    """InputError, before any row runs, unless the plan's design columns are the model's variables (then
    any profile genes, profile.*, twin.core.profile_space) and every row is one the model can run: its
    design values physical and inside the declared ranges (unless options.beyond_declared), the law's
    ordered pairs in order in that row (twin.model.admissible.check_table), its machine one the model
    can run, and its law one the step and the run can carry out (twin.sim.runnable)."""
    options = options or SimOptions()
    profile = profile or SpinProfile()
    model = tuple(n for n in plan.design_names if not profile_space.is_profile(n))
    genes = plan.design_names[len(model):]
    if model != twin.variable_names or any(not profile_space.is_profile(n) for n in genes):
        raise InputError(f"the sweep's design columns ({', '.join(plan.design_names)}) are not the model's variables "
                         f"({', '.join(twin.variable_names)})")
    values = plan.designs[:, :len(model)]
    admissible.check_table(twin, model, values, options.beyond_declared,
                           label=lambda i: f"row {int(plan.index[i])}")
    profiles = [profile]
    for j, name in enumerate(genes, start=len(model)):
        for value in np.unique(plan.designs[:, j]):
            p = profile.replace(**{name[len(profile_space.PREFIX):]: float(value)})
            if name == profile_space.PREFIX + "rpm" and value == plan.designs[:, j].max():
                profiles.append(p)  # the fastest drive: what a feedback law's sampling must follow
    base = plan.base_machine or default_machine(twin)
    if loads is not None:
        profiles += loads.runs(base, profile)[1]
    if plan.machine_names and len(plan):
        for row in np.unique(plan.machine_values, axis=0):
            bad = admissible.machine_problem(twin, base.replace(**dict(zip(plan.machine_names, row))))
            if bad:
                first = int(plan.index[np.flatnonzero((plan.machine_values == row).all(axis=1))[0]])
                raise InputError(f"row {first}: {bad}")
    else:
        admissible.check_machine(twin, base)
    if twin.contract.control is not None and len(plan):
        laws = {tuple(sorted(twin.control_values(Design.of(model, r)).items())) for r in np.unique(values, axis=0)}
        check_laws(twin, [dict(v) for v in sorted(laws)], list(dict.fromkeys(profiles)), options)


_CHECKED = ("columns", "plan_sha256", "model_sha256", "profile_sha256", "windows", "integrator", "loads")


def _check_settings(files: SweepFiles, settings: dict) -> None:
    try:
        old = json.loads(files.meta.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:  # UnicodeDecodeError is a ValueError
        raise InputError(f"cannot read {str(files.meta)!r} ({e}); pass `overwrite=True` to start the sweep again") from None
    if not isinstance(old, dict):
        raise InputError(f"{str(files.meta)!r} is not a twin sweep's settings (a JSON object); pass `overwrite=True` "
                         "to start the sweep again")
    differ = [k for k in _CHECKED if old.get(k) != json.loads(json.dumps(settings.get(k)))]
    if differ:
        what = ", ".join(k.replace("_sha256", "") for k in differ)
        raise InputError(f"{str(files.out)!r} holds a sweep with a different {what}; use another `out`, "
                         f"or `overwrite=True` to replace it")


def _done_rows(files: SweepFiles, plan: Plan, want: Sequence[str]) -> tuple[dict[str, np.ndarray] | None, np.ndarray]:
    """Rows already on disk (checked against the plan) and their positions in the plan."""
    source = files.journal if files.journal.exists() else files.out if files.out.exists() else None
    if source is None:
        return None, np.zeros(0, np.int64)
    if source == files.journal and drop_partial_line(source):
        print(f"twin sweep: {str(source)!r}: dropped an incomplete last line (an interrupted write)", file=sys.stderr)
    if source.stat().st_size == 0:
        return None, np.zeros(0, np.int64)
    cols = read_results(source)
    if list(cols) != list(want):
        raise InputError(f"{str(source)!r} has columns {list(cols)}, not those of this sweep; use `overwrite=True`")
    idx = cols["index"]
    pos = np.searchsorted(plan.index, idx)
    ok = (pos < len(plan)) & (plan.index[np.minimum(pos, len(plan) - 1)] == idx) if len(plan) else pos < 0
    if not np.all(ok):
        raise InputError(f"{str(source)!r} has row index {int(idx[~ok][0])}, which this sweep does not have")
    if len(np.unique(idx)) != len(idx):
        raise InputError(f"{str(source)!r} holds a row index twice; it was not written by one twin sweep")
    stored = np.column_stack([cols[f] for f in plan.design_names])
    if not np.array_equal(stored, plan.designs[pos]):
        raise InputError(f"{str(source)!r} holds other designs than this sweep at the same indices; "
                         f"use `overwrite=True`")
    for j, name in enumerate(plan.machine_names):
        if not np.array_equal(cols[name], plan.machine_values[pos, j]):
            raise InputError(f"{str(source)!r} holds other {name} values than this sweep; use `overwrite=True`")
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
        return feasible(self.columns["status"], self.columns["stepping_ok"])


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during a sweep; done rows are in out (done of total); resumable: out is a
    regular file the same sweep resumes from (a stream such as a pipe is not)."""

    def __init__(self, done: int, total: int, out: Path | None, resumable: bool = True):
        super().__init__(f"{done} of {total} designs done")
        self.done, self.total, self.out, self.resumable = done, total, out, resumable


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


def run_sweep(twin: TwinModel, plan: Plan, out: str | Path | None = None, *, backend: Evaluator | None = None,
              profile: SpinProfile | None = None, windows: Windows | None = None, options: SimOptions | None = None,
              progress: bool | Callable[[int], None] = False, overwrite: bool = False,
              on_chunk: Callable[[list, list], None] | None = None,
              loads=None, aggregate: str = "worst") -> SweepResult:
    """Evaluate every row of the plan on the backend (default: local), streaming rows to out.

    out: a .csv (rows appended and fsynced per chunk) or .parquet (rows journalled to
    OUT.partial.csv, converted when the sweep completes). An existing out of the same sweep is
    resumed: its rows are kept and only missing indices run. overwrite: start again instead.
    An out that is not a regular file ("-" for standard output, a pipe, a device) is a stream:
    CSV rows are written to it as chunks finish (a Parquet file once complete), never replaced,
    with no OUT.sweep.json and nothing to resume from.
    progress: True for a tqdm bar on stderr (rate, ETA), or a callable(n) after each chunk.
    on_chunk(designs, metrics): called after each chunk with its designs and their Metrics (a
    load set's: the aggregate), e.g. to stream it into a live view.
    Ctrl-C / SIGTERM raise SweepInterrupted after the finished chunks are safely on disk.
    loads: a twin.evaluation.loads.LoadSet: every row runs every case (one evaluation per chunk) and the row
    holds the aggregate (twin.evaluation.loads.SWEEP_KEYS, by `aggregate`) and each case's f3 and margin.
    A plan whose design columns end in profile genes (profile.*, after the model's variables) sweeps
    the drive too: each row's genes shape its profile from `profile`, and a row whose drive is not
    steady over the steady window is dead (profile_not_steady), not measured.
    backend: any twin.evaluation.backend.Evaluator (default: this process).
    """
    backend = backend or LocalBackend()
    profile = profile or SpinProfile()
    placed = windows is None  # a steady window placed by default must lie at a steady speed in every load case
    windows = windows or Windows.for_profile(profile)  # the library's default, as the CLI's
    windows.check(profile)
    options = options or SimOptions()
    if plan.base_machine is None:
        plan = dataclasses.replace(plan, base_machine=default_machine(twin))
    plan.check_machines()
    check_plan(twin, plan, profile, options, loads)
    varied = {n: f"the sweep's {n} column" for n in plan.machine_names} | {
        n[len(profile_space.PREFIX):]: f"the sweep's {n} column" for n in plan.design_names if profile_space.is_profile(n)}
    check_not_overridden(varied, overrides(backend), f"the evaluator ({backend.describe()})")
    if loads is not None:
        loads.check_free(varied)
    stream = Path(out) if out is not None and rename_target(out) is None else None  # written in place
    files = SweepFiles.for_output(out) if out is not None and stream is None else None
    genes = any(profile_space.is_profile(n) for n in plan.design_names)
    if genes:  # each row's profile genes shape its drive; a drive not steady where it is measured is dead
        backend = Steady(backend)
    if loads is not None:
        from twin.evaluation import loads as loads_mod

        loads.check(twin, plan.base_machine, profile, windows, require_steady=placed)
        backend = loads_mod.LoadSets(backend, loads, aggregate)
        keys, extra = loads_mod.SWEEP_KEYS, loads_mod.sweep_extra_keys(loads)
    else:
        keys, extra = METRIC_KEYS, extra_metric_keys(twin, options)
    if genes:
        backend = ProfileGenes(backend)
    names = result_columns(plan, extra, keys)
    settings = _settings(twin, plan, names, profile, windows, options) if files else None
    if settings is not None and loads is not None:
        settings["loads"] = loads.as_dict() | {"aggregate": aggregate}
    done_cols, done_pos = None, np.zeros(0, np.int64)
    if stream is not None:
        check_writable(stream, "`out`")
    if files:
        check_writable(files.out, "`out`")
        if overwrite:
            for f in (files.journal, files.out, files.meta):
                f.unlink(missing_ok=True)
        if files.meta.exists():
            _check_settings(files, settings)
        elif files.journal.exists() or files.out.exists():
            raise InputError(f"{str(files.out)!r} exists but was not started by twin sweep (no "
                             f"{files.meta.name}); use another `out`, or `overwrite=True` to replace it")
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
            yield Runs.of(plan.design_list(rows), plan.machine_list(rows), profile)

    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=len(plan), initial=len(done_pos), unit="design", desc="sweep", file=sys.stderr,
                   dynamic_ncols=True, smoothing=0.05, mininterval=0.5)
    done = len(done_pos)
    journal = None
    try:
        with sigterm_as_interrupt(), contextlib.ExitStack() as stack:
            if files and len(todo):
                fresh = not files.journal.exists() or files.journal.stat().st_size == 0
                journal = stack.enter_context(files.journal.open("a", newline=""))
            elif stream is not None and not is_parquet(stream):
                journal, fresh = stack.enter_context(open_in_place(stream)), True
            if journal is not None and fresh:
                _put(journal, ",".join(names) + "\n")
            with contextlib.closing(backend.run_chunks(twin, chunks(), windows, options)) as results:
                for n, metrics in results:
                    rows = in_flight.pop(n)
                    if journal is not None:
                        _put(journal, csv_lines(plan, rows, metrics, extra, keys))
                    _append_columns(new_cols, plan, rows, metrics, extra, keys)
                    done += len(rows)
                    if bar is not None:
                        bar.update(len(rows))
                    elif callable(progress):
                        progress(len(rows))
                    if on_chunk is not None:
                        on_chunk(plan.design_list(rows), metrics)
    except KeyboardInterrupt:
        raise SweepInterrupted(done, len(plan), files.out if files else stream, resumable=stream is None) from None
    finally:
        if bar is not None:
            bar.close()
    columns = _merge(plan, done_cols, new_cols)
    if files:
        _finish(files, names, columns)
    elif stream is not None and is_parquet(stream):
        write_parquet(stream, columns)
    return SweepResult(columns, evaluated=len(todo), resumed=len(done_pos), out=files.out if files else stream)


def _put(fh, text: str) -> None:
    """Rows handed on at once: flushed, and on a file fsynced (a kill loses only chunks in flight)."""
    fh.write(text)
    fh.flush()
    try:
        fd = fh.fileno()
    except (OSError, ValueError, io.UnsupportedOperation):  # a stream without a descriptor (captured stdout)
        return
    if stat.S_ISREG(os.fstat(fd).st_mode):  # a pipe or terminal has nothing to sync
        os.fsync(fd)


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
    if is_parquet(files.out):
        if files.journal.exists():
            write_parquet(files.out, columns)
            files.journal.unlink()
        return
    on_disk = read_results(files.journal)["index"]
    if not np.array_equal(on_disk, columns["index"]):
        write_csv_sorted(files.out, columns, names)
