"""What an optimisation gives: each generation as users read it, the result and its Pareto front."""

from __future__ import annotations

import dataclasses

import numpy as np

from twin.core.design import Design
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Windows
from twin.core.profiles import SpinProfile
from twin.core.space import DesignSpace
from twin.model.twin_model import TwinModel
from twin.sim.simulation import SimOptions
from twin.studies.optimize.settings import GASettings


@dataclasses.dataclass(frozen=True)
class Generation:
    """One generation's record (generation 0 is the initial population). For NSGA-II runs the
    fitness columns are sums of the (differently scaled) objectives: a progress signal only."""

    generation: int
    best_fitness: float
    mean_fitness: float
    total_fitness: float
    dead: int
    evaluations: int
    best_design: dict

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class GAResult:
    """What a run found. `termination` says which rule stopped it and at which generation."""

    best_design: Design
    best_metrics: Metrics
    best_fitness: float
    history: list[Generation]
    termination: dict
    evaluations: int
    settings: GASettings
    space: DesignSpace
    machine: Machine
    profile: SpinProfile | None = None
    windows: Windows | None = None
    options: SimOptions | None = None
    twin: TwinModel | None = None  # the model the run used (on resume: the checkpoint's)
    pareto: list[dict] | None = None
    populations: list[tuple[np.ndarray, np.ndarray]] | None = None  # gene rows and fitness, per generation
    fronts: list[np.ndarray] | None = None  # NSGA-II: objective values of each generation's front
    best_evaluation: int | None = None  # designs simulated up to and including the returned one's first run
    statuses: dict[str, int] | None = None  # every design evaluated, counted by status
    budget: int | None = None  # simulations the run could spend (fresh children: population x generations)
    polish: list[dict] | None = None  # each polish of the best: generation, fitness from and to, simulated, done

    def as_dict(self) -> dict:
        out = {
            "best": {"design": self.best_design.as_dict(), "metrics": self.best_metrics.as_dict(),
                     "fitness": self.best_fitness},
            "history": [g.as_dict() for g in self.history],
            "termination": self.termination,
            "evaluations": self.evaluations,
            "budget": self.budget,
            "best_evaluation": self.best_evaluation,
            "generations_meaning": self.settings.generations_meaning,
            "seed": self.settings.seed,
            "settings": self.settings.as_dict(),
            "machine": self.machine.as_dict(),
            "space": {"name": self.space.name, "genes": {g.name: (list(g.levels) if g.discrete else
                                                                  {"low": g.low, "high": g.high})
                                                         for g in self.space.genes}},
        }
        if hasattr(self.best_metrics, "case_list"):  # a load set (twin.evaluation.loads.LoadResult): each case kept
            out["best"]["cases"] = self.best_metrics.case_list()
        if self.polish is not None:
            out["polish"] = self.polish
        if self.pareto is not None:
            out["pareto"] = self.pareto
        return out

    def limiting_case(self) -> str | None:
        """With a load set, the case that limits the best design (the first it dies in, else the one
        of lowest fitness); None for a run scored on one machine."""
        from twin.evaluation.loads import LoadResult

        m = self.best_metrics
        return m.worst_case(self.settings.fitness) if isinstance(m, LoadResult) else None

    def best_run_metrics(self) -> Metrics:
        """The Metrics of the run best_run gives: with a load set, its limiting case's."""
        case = self.limiting_case()
        return self.best_metrics if case is None else self.best_metrics.case(case)

    def best_run(self, loads=None) -> tuple[Design, Machine, SpinProfile]:
        """(the model's design, the machine, the profile) that run the best design again: profile
        genes go back into the profile; given the load set it was scored on, the machine and profile
        of its limiting case."""
        from twin.core import profile_space

        design, profile = profile_space.split(self.best_design, self.profile)
        machine, case = self.machine, self.limiting_case()
        if loads is not None and case is not None:
            c = loads.cases[loads.names.index(case)]
            machine, profile = c.machine_for(machine), c.profile_for(profile)
        return design, machine, profile


class Interrupted(Exception):
    """Raised out of the GA loop on Ctrl-C or SIGTERM; carries the partial result."""

    def __init__(self, result: GAResult | None):
        super().__init__("interrupted")
        self.result = result


def pareto_mask(objectives: np.ndarray) -> np.ndarray:
    """Rows not dominated by any other row (all objectives maximised)."""
    obj = np.asarray(objectives, float)
    keep = np.ones(len(obj), bool)
    for i in range(len(obj)):
        if keep[i]:
            dominated = np.all(obj[i] >= obj, axis=1) & np.any(obj[i] > obj, axis=1)
            keep &= ~dominated
    return keep
