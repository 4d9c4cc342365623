"""The one evaluation seam: an Evaluator takes chunks of runs and scores every run.

Implemented by twin.evaluation.backend's LocalBackend and DaskBackend; twin.evaluation.loads.LoadSets
and twin.evaluation.genes' ProfileGenes and Steady make an evaluator out of any other.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    from twin.core.metrics import Windows
    from twin.core.runs import Runs
    from twin.model.twin_model import TwinModel
    from twin.sim.options import SimOptions


@runtime_checkable
class Evaluator(Protocol):
    """Runs in, one scored result per run out (twin.core.metrics.Scored), wherever they run.

    The one extension point of evaluate, optimize, sweep, envelope and sensitivity: LocalBackend
    (this process) and DaskBackend (a cluster) implement it, and the wrappers (twin.evaluation.loads.
    LoadSets, twin.evaluation.genes.ProfileGenes and Steady) turn any evaluator into another.
    """

    name: str

    def chunk_size(self, n: int, options: SimOptions) -> int:
        """Runs per chunk when n runs are to be evaluated."""

    def run_chunks(self, twin: TwinModel, chunks: Iterable[Runs], windows: Windows,
                   options: SimOptions) -> Iterator[tuple[int, list]]:
        """(chunk number, one result per run) as chunks finish (not necessarily in order); chunks
        is consumed lazily, so a sweep of any size stays in bounded memory."""

    def evaluate(self, twin: TwinModel, designs=None, machines=None, profile=None, windows: Windows | None = None,
                 options: SimOptions | None = None, progress: Callable[[int], None] | None = None) -> list:
        """One result per run (Runs.of broadcasts the inputs), in input order."""

    def describe(self) -> str: ...

    def close(self) -> None: ...

    # Optional (twin.evaluation.backend.Backend has both): planned(runs) -> the runs it will simulate
    # for these (what evaluate checks before any work, twin.sim.runnable.check_runs); overrides() ->
    # the machine and profile fields it writes over every run's own (a load set's cases), which a
    # study must not vary (twin.evaluation.loads.check_not_overridden).
