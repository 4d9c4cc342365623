"""The paper's genetic algorithm (PAPER.md section 3) on PyGAD, one batched evaluation per generation.

PyGAD stays inside this module: it proposes gene vectors, twin.evaluate simulates each new design
once (a cache keyed by the exact design), and the paper's rules are applied here: dead members
(stepping constraint violated, or a diverged run) score 0 and get no offspring, and the two-stage
termination picks the result.
"""

from __future__ import annotations

import dataclasses
import math
import signal
from collections.abc import Callable
from pathlib import Path

import cloudpickle
import numpy as np
import pygad

from twin.design import Design
from twin.errors import InputError
from twin.evaluate import evaluate
from twin.machine import Machine
from twin.metrics import Metrics, Windows
from twin.model import TwinModel
from twin.output import atomic_write_bytes
from twin.profiles import SpinProfile
from twin.simulation import SimOptions
from twin.space import DesignSpace

FITNESS = ("f1", "f2", "f3")
# Objectives for the multi-objective run (all maximised, as PyGAD's NSGA-II does).
OBJECTIVES = {
    "transient": ("1/Span_tr", lambda m: 1.0 / m.span_tr_m),
    "steady": ("1/Span_st", lambda m: 1.0 / m.span_st_m),
    "radial": ("1/radial_max", lambda m: 1e3 / m.radial_max_mm),
}
SELECTIONS = ("rws", "sus", "sss", "rank", "tournament", "random")
CROSSOVERS = ("single_point", "two_points", "uniform", "scattered")
MUTATIONS = ("random", "swap", "inversion", "scramble")


@dataclasses.dataclass(frozen=True)
class GASettings:
    """GA knobs. Defaults follow the paper where it speaks (rws, crossover + mutation on the genotype,
    two-stage termination) and a classic simple GA where it is silent (no elitism, Pc 0.85)."""

    fitness: str = "f3"
    population: int = 50
    generations: int = 100  # the cap of the second stage
    seed: int = 0
    selection: str = "rws"
    crossover: str = "single_point"
    crossover_probability: float = 0.85
    mutation: str = "random"
    mutation_probability: float = 0.05  # per gene
    elitism: int = 0
    stall_tolerance: float = 0.01  # a: relative change of the total fitness of a generation
    stall_generations: int = 5
    objectives: tuple[str, ...] = ()  # non-empty: NSGA-II over these instead of `fitness`

    def __post_init__(self):
        if self.objectives:
            bad = [o for o in self.objectives if o not in OBJECTIVES]
            if bad or len(self.objectives) < 2:
                raise InputError(f"--objectives needs two or more of {', '.join(OBJECTIVES)}, got "
                                 f"{','.join(self.objectives)}")
        elif self.fitness not in FITNESS:
            raise InputError(f"unknown fitness {self.fitness!r}; expected one of {', '.join(FITNESS)}")
        if self.population < 2:
            raise InputError(f"--population must be >= 2, got {self.population}")
        if self.generations < 1:
            raise InputError(f"--generations must be >= 1, got {self.generations}")
        for name, choices in (("selection", SELECTIONS), ("crossover", CROSSOVERS), ("mutation", MUTATIONS)):
            if getattr(self, name) not in choices:
                raise InputError(f"unknown {name} {getattr(self, name)!r}; expected one of {', '.join(choices)}")
        for name in ("crossover_probability", "mutation_probability"):
            if not 0 <= getattr(self, name) <= 1:
                raise InputError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0 <= self.elitism < self.population:
            raise InputError(f"--elitism must be in [0, population), got {self.elitism}")
        if not self.stall_tolerance >= 0 or self.stall_generations < 1:
            raise InputError("stall tolerance must be >= 0 and stall generations >= 1")

    @property
    def multi_objective(self) -> bool:
        return bool(self.objectives)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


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

    def as_dict(self) -> dict:
        out = {
            "best": {"design": self.best_design.as_dict(), "metrics": self.best_metrics.as_dict(),
                     "fitness": self.best_fitness},
            "history": [g.as_dict() for g in self.history],
            "termination": self.termination,
            "evaluations": self.evaluations,
            "seed": self.settings.seed,
            "settings": self.settings.as_dict(),
            "machine": self.machine.as_dict(),
            "space": {"name": self.space.name, "genes": {g.name: (list(g.levels) if g.discrete else
                                                                  {"low": g.low, "high": g.high})
                                                         for g in self.space.genes}},
        }
        if hasattr(self.best_metrics, "case_list"):  # a load set (twin.loads.LoadResult): each case kept
            out["best"]["cases"] = self.best_metrics.case_list()
        if self.pareto is not None:
            out["pareto"] = self.pareto
        return out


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


class _Run:
    """State of one GA run; everything here goes into the checkpoint."""

    def __init__(self, twin: TwinModel, space: DesignSpace, settings: GASettings, machine: Machine,
                 profile: SpinProfile, windows: Windows, options: SimOptions, evaluator=None, backend=None):
        self.twin, self.space, self.settings = twin, space, settings
        self.machine, self.profile, self.windows, self.options = machine, profile, windows, options
        self.evaluator = evaluator
        self.backend = backend
        self.cache: dict[tuple[float, ...], Metrics] = {}
        self.history: list[Generation] = []
        self.populations: list[tuple[np.ndarray, np.ndarray]] = []
        self.fronts: list[np.ndarray] = []
        self.best_all: tuple[float, Design] | None = None
        self.stall = 0
        self.stopped_at: int | None = None
        self.ga: pygad.GA | None = None
        self.progress: Callable[[Generation], None] | None = None

    # -- evaluation ------------------------------------------------------------------------------
    def metrics_of(self, designs: list[Design]) -> list[Metrics]:
        todo = list(dict.fromkeys(d.as_tuple() for d in designs if d.as_tuple() not in self.cache))
        if todo:
            new = [Design.of(self.space.base.names, t) for t in todo]
            if self.evaluator is not None:
                got = self.evaluator(new)
            else:
                got = evaluate(self.twin, new, self.machine, self.profile, self.windows, self.options,
                               backend=self.backend)
            self.cache.update(zip(todo, got))
        return [self.cache[d.as_tuple()] for d in designs]

    def score(self, m: Metrics):
        if self.settings.multi_objective:
            dead = m.status != "ok" or not m.stepping_ok
            return [0.0 if dead else OBJECTIVES[o][1](m) for o in self.settings.objectives]
        return m.fitness(self.settings.fitness)

    def fitness_batch(self, ga, solutions, solution_idx):
        scores = [self.score(m) for m in self.metrics_of(self.space.designs(solutions))]
        if self.settings.multi_objective:
            return np.array(scores, float)
        scores = np.array(scores, float)
        if self.settings.selection in ("rws", "sus") and not scores.any():
            # A wholly dead batch: roulette needs a non-zero total, so choose among them uniformly.
            return np.full(scores.shape, 1e-300)
        return scores

    # -- bookkeeping per generation ----------------------------------------------------------------
    def record(self, ga) -> None:
        gen = ga.generations_completed
        if self.history and self.history[-1].generation >= gen:
            return
        designs = self.space.designs(ga.population)
        metrics = self.metrics_of(designs)
        if self.settings.multi_objective:
            obj = np.array([self.score(m) for m in metrics], float)
            alive = obj.any(axis=1)
            live = obj[alive]
            self.fronts.append(live[pareto_mask(live)] if len(live) else np.zeros((0, obj.shape[1])))
            fit = obj.sum(axis=1)
        else:
            fit = np.array([m.fitness(self.settings.fitness) for m in metrics])
        dead = int(sum(m.status != "ok" or not m.stepping_ok for m in metrics))
        i = int(np.argmax(fit))
        if self.best_all is None or fit[i] > self.best_all[0]:
            self.best_all = (float(fit[i]), designs[i])
        g = Generation(generation=gen, best_fitness=float(fit[i]), mean_fitness=float(fit.mean()),
                       total_fitness=float(fit.sum()), dead=dead, evaluations=len(self.cache),
                       best_design=designs[i].as_dict())
        self.history.append(g)
        self.populations.append((np.array(ga.population, float), fit))
        if len(self.history) >= 2:
            prev = self.history[-2].total_fitness
            rel = abs(g.total_fitness - prev) / abs(prev) if prev else math.inf
            self.stall = self.stall + 1 if rel < self.settings.stall_tolerance else 0
        if self.progress:
            self.progress(g)

    def on_fitness(self, ga, fitness):
        if ga.generations_completed == 0:
            self.record(ga)

    def on_generation(self, ga):
        self.record(ga)
        if not self.settings.multi_objective and self.stall >= self.settings.stall_generations:
            self.stopped_at = ga.generations_completed
            return "stop"
        return None

    # -- the PyGAD instance ------------------------------------------------------------------------
    def build(self) -> pygad.GA:
        s = self.settings
        gene_space = [list(g.levels) if g.discrete else {"low": g.low, "high": g.high} for g in self.space.genes]
        ga = pygad.GA(
            num_generations=s.generations, num_parents_mating=s.population, sol_per_pop=s.population,
            num_genes=len(self.space.genes), gene_space=gene_space, gene_type=float,
            fitness_func=self.fitness_batch, fitness_batch_size=s.population,
            parent_selection_type="nsga2" if s.multi_objective else s.selection,
            keep_elitism=s.elitism, keep_parents=0, crossover_type=s.crossover,
            crossover_probability=s.crossover_probability, mutation_type=s.mutation,
            mutation_probability=s.mutation_probability, random_seed=s.seed, suppress_warnings=True,
            on_fitness=self.on_fitness, on_generation=self.on_generation)
        return ga

    def attach(self, ga: pygad.GA) -> None:
        ga.fitness_func = self.fitness_batch
        ga.on_fitness = self.on_fitness
        ga.on_generation = self.on_generation
        self.ga = ga

    # -- checkpoints -------------------------------------------------------------------------------
    def checkpoint(self, path: str | Path) -> None:
        ga = self.ga
        hooks = (ga.fitness_func, ga.on_fitness, ga.on_generation)
        ga.fitness_func = ga.on_fitness = ga.on_generation = None
        try:
            state = {k: v for k, v in self.__dict__.items()
                     if k not in ("ga", "progress", "evaluator", "backend", "twin")}
            twin = self.twin
            blob = cloudpickle.dumps({"version": 1, "xml": twin.xml if twin else None,
                                      "where": twin.where if twin else None, "state": state, "ga": ga})
        finally:
            ga.fitness_func, ga.on_fitness, ga.on_generation = hooks
        atomic_write_bytes(path, blob)

    def result(self) -> GAResult:
        s = self.settings
        finished = self.stopped_at is not None
        if finished:
            fit = self.populations[-1][1]
            i = int(np.argmax(fit))
            best_fit, best = float(fit[i]), self.space.design(self.populations[-1][0][i])
            termination = {"stage": 1, "generation": self.stopped_at,
                           "reason": f"total fitness changed by less than {s.stall_tolerance:g} (relative) for "
                                     f"{s.stall_generations} generations; best of the last generation"}
        else:
            best_fit, best = self.best_all
            gen = self.history[-1].generation if self.history else 0
            termination = {"stage": 2, "generation": gen,
                           "reason": ("generation cap reached; best individual of all generations"
                                      if gen >= s.generations else "interrupted; best individual so far")}
        pareto = self.pareto() if s.multi_objective else None
        return GAResult(best_design=best, best_metrics=self.metrics_of([best])[0], best_fitness=best_fit,
                        history=list(self.history), termination=termination, evaluations=len(self.cache),
                        settings=s, space=self.space, machine=self.machine, profile=self.profile,
                        windows=self.windows, options=self.options, twin=self.twin, pareto=pareto, populations=list(self.populations),
                        fronts=list(self.fronts) if s.multi_objective else None)

    def pareto(self) -> list[dict]:
        """Non-dominated feasible designs among everything evaluated."""
        names = self.space.base.names
        items = [(Design.of(names, k), m) for k, m in self.cache.items() if m.status == "ok" and m.stepping_ok]
        if not items:
            return []
        obj = np.array([self.score(m) for _, m in items])
        keep = pareto_mask(obj)
        front = [dict(design=d.as_dict(), objectives=dict(zip(self.settings.objectives, map(float, o))),
                      span_tr_m=m.span_tr_m, span_st_m=m.span_st_m, radial_max_mm=m.radial_max_mm,
                      stepping_margin_N=m.stepping_margin_N)
                 for (d, m), o, k in zip(items, obj, keep) if k]
        return sorted(front, key=lambda r: -r["objectives"][self.settings.objectives[0]])


def _load_checkpoint(path: str | Path) -> dict:
    p = Path(path)
    try:
        data = cloudpickle.loads(p.read_bytes())
    except FileNotFoundError:
        raise InputError(f"checkpoint {str(p)!r} not found") from None
    except Exception as e:
        raise InputError(f"checkpoint {str(p)!r} cannot be read: {type(e).__name__}") from None
    if not isinstance(data, dict) or data.get("version") != 1:
        raise InputError(f"{str(p)!r} is not a twin optimize checkpoint")
    return data


def optimize(twin: TwinModel, space: DesignSpace, settings: GASettings | None = None,
             machine: Machine | None = None, profile: SpinProfile | None = None,
             windows: Windows | None = None, options: SimOptions | None = None,
             checkpoint: str | Path | None = None, resume: str | Path | None = None,
             progress: Callable[[Generation], None] | None = None, evaluator=None, backend=None) -> GAResult:
    """Run the GA; returns the result. On Ctrl-C/SIGTERM raises Interrupted with the partial result.

    checkpoint: written atomically after every generation. resume: a checkpoint to continue from
    (its settings, space, machine, profile and cache are used; the run ends where an
    uninterrupted one would, bit for bit). backend: a twin.backend.Backend (e.g. DaskBackend) that
    runs each generation's new designs; results are identical to local ones. evaluator: a callable
    list[Design] -> list[Metrics] that replaces the simulation altogether (tests, surrogates).
    """
    if resume is not None:
        data = _load_checkpoint(resume)
        twin = TwinModel(data["xml"], data["where"]) if data["xml"] is not None else None
        run = _Run.__new__(_Run)
        run.__dict__.update(data["state"])
        run.twin, run.evaluator, run.backend, run.progress = twin, evaluator, backend, None
        run.attach(data["ga"])
        if run.stopped_at is not None or run.ga.generations_completed >= run.settings.generations:
            return run.result()
        run.ga.num_generations = run.settings.generations - run.ga.generations_completed
    else:
        settings = settings or GASettings()
        profile = profile or SpinProfile()
        windows = windows or Windows()
        windows.check(profile)
        run = _Run(twin, space, settings, machine or twin.machine, profile, windows,
                   options or SimOptions(), evaluator, backend)
        run.attach(run.build())
    run.progress = progress
    if checkpoint is not None:
        user_progress = run.progress

        def progress_and_save(g: Generation) -> None:
            if user_progress:
                user_progress(g)
            run.checkpoint(checkpoint)

        run.progress = progress_and_save

    def on_term(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term) if _main_thread() else None
    try:
        run.ga.run()
    except KeyboardInterrupt:
        raise Interrupted(run.result() if run.history else None) from None
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    return run.result()


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()
