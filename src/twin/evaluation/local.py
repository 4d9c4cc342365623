"""Designs in, metrics out: the evaluation every command uses, chunked so memory stays bounded."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TYPE_CHECKING

from twin.core.design import Design
from twin.core.machine import Machine

if TYPE_CHECKING:  # numpy and mujoco load when an evaluation runs, not with `import twin`
    from twin.core.metrics import Metrics, Scored, Windows
    from twin.core.runs import Runs
    from twin.evaluation.evaluator import Evaluator
    from twin.model.twin_model import TwinModel
    from twin.core.profiles import SpinProfile
    from twin.sim.simulation import SimOptions


def evaluate(twin: TwinModel, designs: Sequence[Design], machines: Sequence[Machine] | Machine | None = None,
             profile: SpinProfile | Sequence[SpinProfile] | None = None, windows: Windows | None = None,
             options: SimOptions | None = None,
             progress: Callable[[int], None] | None = None, backend: Evaluator | None = None,
             on_chunk: Callable[[int, list[Metrics]], None] | None = None) -> list[Scored]:
    """Metrics of every (design, machine) pair; trajectories are dropped chunk by chunk.

    profile may be one profile for all pairs or a list, one per pair (twin.core.runs.Runs.of).
    backend: any twin.evaluation.backend.Evaluator (e.g. DaskBackend, or a load set's LoadSets) to
    run the chunks on, and score them; None runs them here.
    on_chunk(start, metrics): called as each chunk finishes with the index of its first pair and
    its results (chunks may finish out of order on a backend), e.g. for a live view.
    """
    from twin.core.metrics import Windows
    from twin.core.runs import Runs
    from twin.sim.options import SimOptions
    from twin.model.twin_model import default_machine
    from twin.sim.runnable import check_runs

    if backend is not None:
        return backend.evaluate(twin, designs, machines, profile, windows, options, progress,
                                **({"on_chunk": on_chunk} if on_chunk is not None else {}))
    windows = windows or Windows.for_profile(profile)  # the library's default, as the CLI's
    options = options or SimOptions()
    runs = Runs.of(list(designs), machines, profile, twin.design, default_machine(twin))
    if not len(runs):
        return []
    for p in runs.distinct_profiles():
        windows.check(p)
    check_runs(twin, runs, options)  # every refusal before the work
    out: list[Metrics] = []
    for metrics in evaluate_chunks(twin, runs.chunks(options.chunk), windows, options):
        if on_chunk is not None:
            on_chunk(len(out), metrics)
        out.extend(metrics)
        if progress:
            progress(len(metrics))
    return out


def evaluate_chunks(twin: TwinModel, chunks: Iterable[Runs], windows: Windows,
                    options: SimOptions) -> Iterator[list[Metrics]]:
    """The metrics of each chunk of runs, in order, taking chunks one at a time (windows already
    checked against them). On the worlds engine the next chunk rolls out while this one's metrics
    are computed and used; on the warp engine chunks are gathered into device batches and
    measured there (twin.sim.warp_engine.evaluate_stream); on the reference runner the chunks run one after another."""
    from twin.core.metrics import compute_metrics
    from twin.sim import engine
    from twin.sim.simulation import runner_for

    feedback = twin.contract.control is not None and twin.contract.control.feedback
    if options.engine == "worlds" and not feedback:  # a feedback law steps from Python (sim.feedback)
        for trajs in engine.stream(twin, (r.lists() for r in chunks), options, detail="metrics", reuse=True):
            metrics = [compute_metrics(tr, windows) for tr in trajs]
            del trajs  # given up before the next chunk (stream reuses their arrays)
            yield metrics
        return
    if options.engine == "warp" and not feedback:  # device batches, measured on the device
        from twin.sim import warp_engine

        yield from warp_engine.evaluate_stream(twin, (r.lists() for r in chunks), options, windows)
        return
    run = runner_for(twin, options)
    for runs in chunks:
        yield [compute_metrics(tr, windows) for tr in run(twin, *runs.lists(), options)]
