"""Designs in, metrics out: the evaluation every command uses, chunked so memory stays bounded."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TYPE_CHECKING

from twin.core.design import Design
from twin.core.machine import Machine

if TYPE_CHECKING:  # numpy and mujoco load when an evaluation runs, not with `import twin`
    from twin.core.metrics import Metrics, Windows
    from twin.model.twin_model import TwinModel
    from twin.core.profiles import SpinProfile
    from twin.sim.simulation import SimOptions


def evaluate(twin: TwinModel, designs: Sequence[Design], machines: Sequence[Machine] | Machine | None = None,
             profile: SpinProfile | Sequence[SpinProfile] | None = None, windows: Windows | None = None,
             options: SimOptions | None = None,
             progress: Callable[[int], None] | None = None, backend=None,
             on_chunk: Callable[[int, list[Metrics]], None] | None = None) -> list[Metrics]:
    """Metrics of every (design, machine) pair; trajectories are dropped chunk by chunk.

    profile may be one profile for all pairs or a list, one per pair (simulation.profiles_for).
    backend: a twin.backend.Backend (e.g. DaskBackend) to run the chunks on; None runs them here.
    on_chunk(start, metrics): called as each chunk finishes with the index of its first pair and
    its Metrics (chunks may finish out of order on a backend), e.g. for a live view.
    """
    from twin.sim.engine import chunks_of
    from twin.core.metrics import Windows
    from twin.sim.simulation import SimOptions, broadcast_runs

    if backend is not None:
        return backend.evaluate(twin, designs, machines, profile, windows, options, progress,
                                **({"on_chunk": on_chunk} if on_chunk is not None else {}))
    windows = windows or Windows()
    options = options or SimOptions()
    machines = [twin.machine] if machines is None else [machines] if isinstance(machines, Machine) else machines
    designs, machines, profiles = broadcast_runs(list(designs), machines, profile)
    if not profiles:
        return []
    for p in dict.fromkeys(profiles):
        windows.check(p)
    out: list[Metrics] = []
    for metrics in evaluate_chunks(twin, chunks_of(designs, machines, profiles, options.chunk), windows, options):
        if on_chunk is not None:
            on_chunk(len(out), metrics)
        out.extend(metrics)
        if progress:
            progress(len(metrics))
    return out


def evaluate_chunks(twin: TwinModel, chunks: Iterable, windows: Windows, options: SimOptions) -> Iterator[list[Metrics]]:
    """The metrics of each (designs, machines, profile) chunk, in order, taking chunks one at a time
    (profile: one for the chunk or one per pair; windows already checked against them). On the
    worlds engine the next chunk rolls out while this one's metrics are computed and used."""
    from twin.core.metrics import compute_metrics
    from twin.sim.simulation import broadcast_runs, simulate

    runs = (broadcast_runs(list(d), list(m), p) for d, m, p in chunks)
    if options.engine == "worlds":
        from twin.sim import engine

        for trajs in engine.stream(twin, runs, options, detail="metrics", reuse=True):
            metrics = [compute_metrics(tr, windows) for tr in trajs]
            del trajs  # given up before the next chunk (stream reuses their arrays)
            yield metrics
        return
    for ds, ms, ps in runs:
        same = all(p is ps[0] for p in ps)
        yield [compute_metrics(tr, windows) for tr in simulate(twin, ds, ms, ps[0] if same else ps, options)]
