"""Profile genes and the steady screen, as evaluators made of any evaluator.

ProfileGenes: designs may carry profile genes (profile.*, twin.core.profile_space); each run's
design is cut into the model's design and the SpinProfile its genes make from the run's profile,
so optimize and sweep search the drive through any evaluator (local, Dask, a load set's).

Steady: a run whose commanded speed is not steady over the steady window cannot be measured
there; it is not simulated, and is dead with status profile_not_steady.
"""

from __future__ import annotations

import collections
from collections.abc import Iterable, Iterator

from twin.core.errors import InputError
from twin.core.metrics import Metrics, Windows
from twin.core.profile_space import split
from twin.core.profiles import SpinProfile
from twin.core.runs import Runs
from twin.evaluation.backend import Wrapper
from twin.model.twin_model import TwinModel
from twin.sim.options import SimOptions

NOT_STEADY = "profile_not_steady"  # a proposed profile that is not at its top speed over the steady window


def split_runs(runs: Runs) -> Runs:
    """The runs with each design's profile genes turned into its run's profile."""
    pairs = [split(d, p) for d, p in zip(runs.designs, runs.profiles)]
    return Runs([d for d, _ in pairs], runs.machines, [p for _, p in pairs])


class ProfileGenes(Wrapper):
    """The inner evaluator, on runs whose designs' profile genes have become their profiles."""

    def rewrite(self, runs: Runs) -> Runs:
        return split_runs(runs)

    def run_chunks(self, twin: TwinModel, chunks: Iterable[Runs], windows: Windows,
                   options: SimOptions) -> Iterator[tuple[int, list]]:
        results = self.inner.run_chunks(twin, (split_runs(r) for r in chunks), windows, options)
        try:
            yield from results
        finally:
            close = getattr(results, "close", None)
            if close:
                close()


def unsteady(profile: SpinProfile, windows: Windows) -> str | None:
    """Why the steady window cannot measure this profile's run (its command still moves there), or None."""
    try:
        windows.check(profile, require_steady=True)
    except InputError as e:
        return str(e)
    return None


class Steady(Wrapper):
    """The inner evaluator on the runs that are steady over the steady window; the others are dead
    (Metrics.failed(NOT_STEADY)) without a simulation. A chunk with no steady run never reaches it."""

    def run_chunks(self, twin: TwinModel, chunks: Iterable[Runs], windows: Windows,
                   options: SimOptions) -> Iterator[tuple[int, list]]:
        verdicts: dict[SpinProfile, str | None] = {}
        layout: dict[int, tuple[int, int, list[int]]] = {}  # inner chunk -> (chunk, its runs, the steady ones)
        ready: collections.deque = collections.deque()  # chunks with no steady run: answered at once

        def steady_only():
            k = 0
            for n, runs in enumerate(chunks):
                for p in runs.distinct_profiles():
                    if p not in verdicts:
                        verdicts[p] = unsteady(p, windows)
                todo = [i for i, p in enumerate(runs.profiles) if verdicts[p] is None]
                if not todo:
                    ready.append((n, [Metrics.failed(NOT_STEADY)] * len(runs)))
                    continue
                layout[k] = (n, len(runs), todo)
                k += 1
                yield runs if len(todo) == len(runs) else runs.take(todo)

        results = self.inner.run_chunks(twin, steady_only(), windows, options)
        try:
            for k, got in results:
                while ready:
                    yield ready.popleft()
                n, size, todo = layout.pop(k)
                out: list = [Metrics.failed(NOT_STEADY)] * size
                for i, m in zip(todo, got):
                    out[i] = m
                yield n, out
            while ready:
                yield ready.popleft()
        finally:
            close = getattr(results, "close", None)
            if close:
                close()
