"""Where evaluations run: here (batched rollout over all cores) or on a Dask cluster, with the same results.

Both backends are Evaluators: they cut the runs (twin.core.runs.Runs) into chunks and run every
chunk through twin.evaluation.local;
a Dask worker first rebuilds the model from its MJCF text (TwinModel.xml), so no engine object is
ever pickled. What the backend, its chunk size and its threads change is which designs share one
MjModel (twin.sim.engine): nothing, bit for bit, where no constraint solver runs over
several designs of one MjModel (tests/test_backend.py, tests/test_determinism.py), and within the
solver's tolerance, 2e-8 relative, on a model whose batched designs share one (washer2d_sidemotor;
docs/usage.md#determinism).

The task function (evaluate_chunk) lives in this module, so the scheduler and the workers must be
able to import twin (Dask pickles functions by reference and the scheduler unpickles them too): start them from an environment where twin is installed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import logging
import math
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import FIELDS as MACHINE_FIELDS
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Windows
from twin.model.twin_model import TwinModel, default_machine
from twin.core.profiles import SpinProfile
from twin.core.runs import Runs
from twin.evaluation.evaluator import Evaluator  # noqa: F401  (the protocol these backends implement)
from twin.sim.options import SimOptions
from twin.sim.runnable import check_runs

CONNECT_TIMEOUT_S = 5.0  # an unreachable scheduler fails after this long, never hangs
WORKER_WAIT_S = 10.0  # a reachable scheduler must show a worker within this long
MIN_TASK_DESIGNS = 8  # one task's overhead (~1.5 ms per task, measured on 2 cores) is < 1 % of 8 designs' rollout


class Backend:
    """An Evaluator's shared half: evaluate() over run_chunks; subclasses say where chunks run.
    Use as a context manager."""

    name = "backend"

    def chunk_size(self, n: int, options: SimOptions) -> int:
        """Designs per chunk when n designs are to be evaluated."""
        return options.chunk

    def run_chunks(self, twin: TwinModel, chunks: Iterable[Runs], windows: Windows,
                   options: SimOptions) -> Iterator[tuple[int, list[Metrics]]]:
        """Evaluate each chunk of runs; yield (chunk number, metrics) as chunks finish.

        chunks is consumed lazily (a sweep of any size stays in bounded memory); the order of
        completion may differ from the order of submission; windows are already checked.
        """
        raise NotImplementedError

    def evaluate(self, twin: TwinModel, designs: Sequence[Design] | Design | None = None,
                 machines: Sequence[Machine] | Machine | None = None,
                 profile: SpinProfile | Sequence[SpinProfile] | None = None, windows: Windows | None = None,
                 options: SimOptions | None = None, progress: Callable[[int], None] | None = None,
                 on_chunk: Callable[[int, list[Metrics]], None] | None = None) -> list:
        """Same call and result as twin.evaluation.local.evaluate (results in input order), run here;
        on_chunk(start, results) as each chunk finishes (e.g. for a live view)."""
        windows = windows or Windows.for_profile(profile)  # the library's default, as evaluate's
        options = options or SimOptions()
        runs = Runs.of(designs, machines, profile, twin.design, default_machine(twin))
        for p in runs.distinct_profiles():
            windows.check(p)
        check_runs(twin, self.planned(runs), options)  # every refusal before the work
        size = self.chunk_size(len(runs), options)
        starts = range(0, len(runs), size)
        out: list[list | None] = [None] * len(starts)
        with contextlib.closing(self.run_chunks(twin, runs.chunks(size), windows, options)) as results:
            for i, metrics in results:
                out[i] = metrics
                if on_chunk is not None:
                    on_chunk(starts[i], metrics)
                if progress:
                    progress(len(metrics))
        return [m for chunk in out for m in chunk]

    def planned(self, runs: Runs) -> Runs:
        """The runs this evaluator simulates for these (a wrapper's rewriting of them): what
        evaluate checks before any work."""
        return runs

    def overrides(self) -> frozenset[str]:
        """The machine fields and profile fields (rpm, tau_s) this evaluator writes over every run's
        own (a load set's cases): a study that varies one of them would vary nothing."""
        return frozenset()

    def describe(self) -> str:
        return self.name

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Wrapper(Backend):
    """An evaluator made of another (inner): chunks of runs are rewritten on the way in and their
    results on the way out; where they run, the chunking and closing are the inner one's."""

    def __init__(self, inner: Evaluator):
        self.inner = inner
        self.name = inner.name

    def chunk_size(self, n: int, options: SimOptions) -> int:
        return self.inner.chunk_size(n, options)

    def rewrite(self, runs: Runs) -> Runs:
        """The runs as this wrapper hands them to the inner evaluator (itself: unchanged)."""
        return runs

    def planned(self, runs: Runs) -> Runs:
        inner = getattr(self.inner, "planned", None)
        runs = self.rewrite(runs)
        return inner(runs) if inner is not None else runs

    def overrides(self) -> frozenset[str]:
        return overrides(self.inner)

    def describe(self) -> str:
        return self.inner.describe()

    def close(self) -> None:
        self.inner.close()


def overrides(evaluator) -> frozenset[str]:
    """What an evaluator writes over every run's machine and profile (Backend.overrides); nothing for
    an evaluator that does not say."""
    fn = getattr(evaluator, "overrides", None)
    return frozenset(fn()) if fn is not None else frozenset()


class LocalBackend(Backend):
    """This process: each chunk is one multi-threaded mujoco.rollout over options.nthread (all cores)."""

    name = "local"

    def run_chunks(self, twin, chunks, windows, options):
        from twin.evaluation.local import evaluate_chunks

        yield from enumerate(evaluate_chunks(twin, chunks, windows, options))

    def describe(self) -> str:
        return f"local ({os.cpu_count()} cores)"


def _design_array(designs: Sequence[Design]) -> np.ndarray:
    return np.array([d.as_tuple() for d in designs], dtype=float).reshape(len(designs), -1)


def _machine_array(machines: Sequence[Machine]) -> np.ndarray:
    return np.array([[getattr(m, f) for f in MACHINE_FIELDS] for m in machines], dtype=float).reshape(-1, len(MACHINE_FIELDS))


def evaluate_chunk(xml: str, where: str, designs: np.ndarray, machines: np.ndarray, profile,
                   windows: Windows, options: SimOptions, files=None) -> list[Metrics]:
    """Worker side of a task: rebuild the model from MJCF text and evaluate one chunk.

    designs: (n, nvariable) in the model's variable order; machines: (n, len(machine.FIELDS)) in that
    order; profile: one SpinProfile or a list, one per row; files: the model's twin_model.Files (the
    files its MJCF refers to travel with it: a worker never reads them from its own folder).
    """
    from twin.evaluation.local import evaluate

    twin = _worker_model(xml, where, files)
    return evaluate(twin, [Design.of(twin.variable_names, row) for row in designs], [Machine(*row) for row in machines],
                    profile, windows, options)


@functools.lru_cache(maxsize=4)
def _worker_model(xml: str, where: str, files=None) -> TwinModel:
    """A worker's model, parsed once per MJCF text: it keeps the engine's compiled bases across tasks."""
    return TwinModel(xml, where, files)


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while worker processes are spawned (they inherit it); restored after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def scheduler_address(text: str) -> str:
    """A scheduler address, or the address inside a scheduler file (dask scheduler --scheduler-file)."""
    p = Path(text)
    if p.suffix == ".json" or p.is_file():
        try:
            address = json.loads(p.read_text())["address"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise InputError(f"`scheduler` {text!r}: not a readable Dask scheduler file ({_one_line(e)})") from None
        if not isinstance(address, str):
            raise InputError(f"`scheduler` {text!r}: its \"address\" must be text like tcp://HOST:PORT, got {address!r}")
        return address
    return text


class DaskBackend(Backend):
    """A Dask cluster: an existing scheduler (address or scheduler file) or a local cluster of N workers.

    scheduler: 'tcp://HOST:PORT' (or a scheduler JSON file); workers: start a LocalCluster of that
    many single-threaded worker processes on this machine. threads_per_task: rollout threads inside
    one task (default: for a local cluster, the cores divided among the workers; for a remote one,
    options.nthread, i.e. all cores of the worker's machine). chunk: designs per task (default
    options.chunk, smaller when few designs would leave workers idle). Connecting fails with
    InputError after timeout_s (default CONNECT_TIMEOUT_S).
    """

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int | None = None, *,
                 threads_per_task: int | None = None, chunk: int | None = None,
                 timeout_s: float | None = None, processes: bool = True):
        if (scheduler is None) == (workers is None):
            raise InputError("the dask backend needs exactly one of a scheduler address or a number of workers")
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise InputError(f"`workers` must be an integer >= 1, got {workers!r}")
        if chunk is not None and chunk < 1:
            raise InputError(f"`chunk` must be >= 1, got {chunk!r}")
        if threads_per_task is not None and threads_per_task < 1:
            raise InputError(f"threads per task must be >= 1, got {threads_per_task!r}")
        from dask.distributed import Client, LocalCluster

        timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
        self.chunk = chunk
        self._cluster = None
        self.threads_per_task = threads_per_task
        if workers is not None:
            if threads_per_task is None:
                self.threads_per_task = max(1, (os.cpu_count() or 1) // workers)
            kw = dict(host="127.0.0.1") if processes else {}
            # No dashboard; the scheduler's HTTP endpoint on a free port, not a clash on :8787.
            # Workers start with SIGINT ignored: Ctrl-C reaches this process only, which stops them.
            with _sigint_ignored():
                self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes,
                                             dashboard_address=None, silence_logs=logging.ERROR,
                                             scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, **kw)
            self.address = self._cluster.scheduler_address
            try:
                self.client = Client(self._cluster, timeout=f"{timeout_s}s")
            except BaseException:
                self.close()
                raise
        else:
            self.address = scheduler_address(scheduler)
            try:
                self.client = Client(self.address, timeout=f"{timeout_s}s")
            except (OSError, ValueError, TypeError) as e:
                raise InputError(f"cannot reach the Dask scheduler at {self.address!r} within {timeout_s:g} s "
                                 f"({_one_line(e)})") from None
            try:
                self.client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except Exception:
                self.close()
                raise InputError(f"the Dask scheduler at {self.address!r} has no workers after {WORKER_WAIT_S:g} s "
                                 f"(start some with: dask worker {self.address})") from None

    def total_threads(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def chunk_size(self, n: int, options: SimOptions) -> int:
        """options.chunk (or the chunk given), but small enough that every worker thread gets a task."""
        cap = self.chunk or options.chunk
        return max(1, min(cap, max(MIN_TASK_DESIGNS, math.ceil(n / self.total_threads()))))

    def run_chunks(self, twin, chunks, windows, options):
        from dask.distributed import as_completed

        if self.threads_per_task is not None:
            options = dataclasses.replace(options, nthread=self.threads_per_task)
        it = iter(chunks)
        futures: dict = {}
        pending = as_completed()
        counter = 0

        def submit_more():
            nonlocal counter
            limit = 2 * self.total_threads()  # a queued task per thread, no more (memory, Ctrl-C)
            while len(futures) < limit:
                try:
                    runs = next(it)
                except StopIteration:
                    return
                profile = runs.shared_profile or list(runs.profiles)  # one object to ship when shared
                f = self.client.submit(evaluate_chunk, twin.xml, twin.where, _design_array(runs.designs),
                                       _machine_array(runs.machines), profile, windows, options, twin.files,
                                       pure=False)
                futures[f] = counter
                pending.add(f)
                counter += 1

        try:
            submit_more()
            while futures:
                f = next(pending)
                i = futures.pop(f)
                yield i, self._result(f)
                submit_more()
        finally:
            if futures:
                self.client.cancel(list(futures))

    def _result(self, future) -> list[Metrics]:
        from twin.core.errors import TwinError

        try:
            return future.result()
        except TwinError:
            raise
        except (ModuleNotFoundError, ImportError) as e:
            raise InputError(f"a Dask worker cannot import twin ({_one_line(e)}); install twin where the "
                             f"scheduler and workers run") from None
        except RuntimeError as e:
            if "deserializ" in str(e).lower():
                raise InputError(f"the Dask scheduler at {self.address!r} cannot load twin's tasks "
                                 f"({_one_line(e)}); install twin where the scheduler and workers run") from None
            raise

    def describe(self) -> str:
        where = f"local cluster, {len(self.client.nthreads())} workers" if self._cluster else self.address
        return f"dask ({where})"

    def close(self) -> None:
        client, cluster = getattr(self, "client", None), self._cluster
        self.client, self._cluster = None, None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
