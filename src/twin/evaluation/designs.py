"""A study's designs → one scored result each: the machine, base profile and windows fixed, any
evaluator underneath, wrapped for profile genes and a load set.

What optimize calls when a design carries profile genes or must survive a load set (its
`evaluator=` also takes any Evaluator, or any callable list[Design] -> results).
"""

from __future__ import annotations

from collections.abc import Sequence

from twin.core.design import Design
from twin.core.machine import Machine
from twin.core.metrics import Scored, Windows
from twin.core.profiles import SpinProfile
from twin.evaluation.backend import LocalBackend
from twin.evaluation.evaluator import Evaluator
from twin.evaluation.genes import ProfileGenes, Steady
from twin.evaluation.loads import LoadSet, LoadSets, check_aggregate
from twin.model.twin_model import TwinModel
from twin.sim.options import SimOptions


def wrapped(inner: Evaluator, loads: LoadSet | None = None, how: str = "worst") -> Evaluator:
    """inner with profile genes, a load set (if any) and the steady screen, in the order that makes
    each run's profile as the paper's GA would: the genes shape the base profile, each case then
    sets its rpm / tau_s, and the final profile must be steady over the steady window."""
    inner = Steady(inner)
    if loads is not None:
        inner = LoadSets(inner, loads, how)
    return ProfileGenes(inner)


class DesignEvaluator:
    """list[Design] -> one result per design (Metrics; with a load set, LoadResult), all the runs of
    one call evaluated together on the evaluator (None: this process)."""

    def __init__(self, twin: TwinModel, machine: Machine, profile: SpinProfile, windows: Windows,
                 options: SimOptions, evaluator: Evaluator | None = None, loads: LoadSet | None = None,
                 how: str = "worst"):
        self.twin, self.machine, self.profile, self.windows, self.options = twin, machine, profile, windows, options
        self.loads, self.how = loads, check_aggregate(how)
        self.evaluator = wrapped(evaluator or LocalBackend(), loads, self.how)

    def __call__(self, designs: Sequence[Design]) -> list[Scored]:
        return self.evaluator.evaluate(self.twin, list(designs), self.machine, self.profile, self.windows,
                                       self.options)
