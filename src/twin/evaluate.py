"""Designs in, metrics out: the evaluation every command uses, chunked so memory stays bounded."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from twin.design import Design
from twin.machine import Machine
from twin.metrics import Metrics, Windows, compute_metrics
from twin.model import TwinModel
from twin.profiles import SpinProfile
from twin.simulation import SimOptions, _broadcast, simulate


def evaluate(twin: TwinModel, designs: Sequence[Design], machines: Sequence[Machine] | Machine | None = None,
             profile: SpinProfile | None = None, windows: Windows | None = None,
             options: SimOptions | None = None,
             progress: Callable[[int], None] | None = None) -> list[Metrics]:
    """Metrics of every (design, machine) pair; trajectories are dropped chunk by chunk."""
    profile = profile or SpinProfile()
    windows = windows or Windows()
    windows.check(profile.duration_s)
    options = options or SimOptions()
    machines = [twin.machine] if machines is None else [machines] if isinstance(machines, Machine) else machines
    designs, machines = _broadcast(list(designs), machines)
    out: list[Metrics] = []
    for start in range(0, len(designs), options.chunk):
        trajs = simulate(twin, designs[start:start + options.chunk], machines[start:start + options.chunk],
                         profile, options)
        out.extend(compute_metrics(tr, windows) for tr in trajs)
        if progress:
            progress(len(trajs))
    return out
