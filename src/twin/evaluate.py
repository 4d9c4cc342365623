"""Designs in, metrics out: the evaluation every command uses, chunked so memory stays bounded."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from twin.design import Design
from twin.machine import Machine

if TYPE_CHECKING:  # numpy and mujoco load when an evaluation runs, not with `import twin`
    from twin.metrics import Metrics, Windows
    from twin.model import TwinModel
    from twin.profiles import SpinProfile
    from twin.simulation import SimOptions


def evaluate(twin: TwinModel, designs: Sequence[Design], machines: Sequence[Machine] | Machine | None = None,
             profile: SpinProfile | Sequence[SpinProfile] | None = None, windows: Windows | None = None,
             options: SimOptions | None = None,
             progress: Callable[[int], None] | None = None, backend=None) -> list[Metrics]:
    """Metrics of every (design, machine) pair; trajectories are dropped chunk by chunk.

    profile may be one profile for all pairs or a list, one per pair (simulation.profiles_for).
    backend: a twin.backend.Backend (e.g. DaskBackend) to run the chunks on; None runs them here.
    """
    from twin.metrics import Windows, compute_metrics
    from twin.simulation import SimOptions, broadcast_runs, simulate

    if backend is not None:
        return backend.evaluate(twin, designs, machines, profile, windows, options, progress)
    windows = windows or Windows()
    options = options or SimOptions()
    machines = [twin.machine] if machines is None else [machines] if isinstance(machines, Machine) else machines
    designs, machines, profiles = broadcast_runs(list(designs), machines, profile)
    if not profiles:
        return []
    for p in dict.fromkeys(profiles):
        windows.check(p)
    out: list[Metrics] = []
    if options.engine == "worlds":  # metrics computed here while the next chunk rolls out
        from twin import engine

        for trajs in engine.stream(twin, designs, machines, profiles, options, detail="metrics"):
            out.extend(compute_metrics(tr, windows) for tr in trajs)
            if progress:
                progress(len(trajs))
        return out
    same = all(p is profiles[0] for p in profiles)
    for start in range(0, len(designs), options.chunk):
        trajs = simulate(twin, designs[start:start + options.chunk], machines[start:start + options.chunk],
                         profiles[0] if same else profiles[start:start + options.chunk], options)
        out.extend(compute_metrics(tr, windows) for tr in trajs)
        if progress:
            progress(len(trajs))
    return out
