"""Design optimisation on one batched evaluation per generation: PyGAD's GA (the default, tuned by
scripts/optimizer_benchmark.py; or the paper's GA of docs/paper.md, `mode="paper"`), NSGA-II,
or scipy's differential evolution (`method="de"`).

PyGAD and scipy stay inside this module: they propose gene vectors, twin.evaluate simulates each new
design once (a cache keyed by the exact design), and the rules are applied here: dead members
(stepping constraint violated, or a diverged run) score 0, the lowest fitness there is.

Two modes:
- default: tournament selection, single-point crossover, mutation 0.2, elitism 1; `generations` populations are
  evaluated (the initial one included); the run stops early when the best design has not
  improved for `patience` generations; the result is the best design ever evaluated.
- paper: roulette wheel, single-point crossover, no elitism, the paper's two-stage termination;
  `generations` is the cap of the second stage (generations + 1 populations, the initial one
  included). Bit for bit the GA twin ran before the default was tuned (commit 1f8e151).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from pathlib import Path

import cloudpickle
import numpy as np
import pygad

from twin.core.design import Design
from twin.core.interrupt import sigterm_as_interrupt
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Scored, Windows, feasible
from twin.core.output import atomic_write_bytes
from twin.core.profiles import SpinProfile
from twin.core.space import DesignSpace
from twin.evaluation.evaluator import Evaluator
from twin.evaluation.local import evaluate
from twin.model.twin_model import TwinModel, default_machine
from twin.sim.simulation import SimOptions, runner_for
from twin.studies.optimize.checkpoint import CHECKPOINT_VERSION, load_checkpoint
from twin.studies.optimize.results import GAResult, Generation, Interrupted, pareto_mask
from twin.studies.optimize.settings import GASettings, OBJECTIVES


class _Run:
    """State of one run (GA or DE); everything here but the hooks and the engine goes into the checkpoint."""

    def __init__(self, twin: TwinModel, space: DesignSpace, settings: GASettings, machine: Machine,
                 profile: SpinProfile, windows: Windows, options: SimOptions, evaluator=None):
        self.twin, self.space, self.settings = twin, space, settings
        self.machine, self.profile, self.windows, self.options = machine, profile, windows, options
        self.evaluator = evaluator
        self.cache: dict[tuple[float, ...], Metrics] = {}
        self.progress: Callable[[Generation], None] | None = None
        self.on_population: Callable[[Generation, list, np.ndarray], None] | None = None
        self.ga: pygad.GA | None = None
        self.restart()

    def restart(self) -> None:
        """Forget the run but not what was simulated: a DE resume replays the run, taking each design from
        the old cache as the run asks for it (so the history's counts come out as they did) and
        simulating only the designs the old run had not reached."""
        self.replay = {**getattr(self, "replay", {}), **getattr(self, "cache", {})}  # a replay may be interrupted too
        self.cache = {}
        self.history: list[Generation] = []
        self.populations: list[tuple[np.ndarray, np.ndarray]] = []
        self.fronts: list[np.ndarray] = []
        self.best_all: tuple[float, Design] | None = None
        self.best_gen = 0  # the generation that last improved best_all
        self.stall = 0
        self.stopped_at: int | None = None

    # -- evaluation ------------------------------------------------------------------------------
    def metrics_of(self, designs: list[Design]) -> list[Metrics]:
        todo = list(dict.fromkeys(d.as_tuple() for d in designs if d.as_tuple() not in self.cache))
        if todo and self.replay:
            self.cache.update((t, self.replay.pop(t)) for t in todo if t in self.replay)
            todo = [t for t in todo if t not in self.cache]
        if todo:
            new = [Design.of(self.space.base.names, t) for t in todo]
            if self.evaluator is None:
                got = evaluate(self.twin, new, self.machine, self.profile, self.windows, self.options)
            elif isinstance(self.evaluator, Evaluator):
                got = self.evaluator.evaluate(self.twin, new, self.machine, self.profile, self.windows, self.options)
            else:
                got = self.evaluator(new)
            self.cache.update(zip(todo, got))
        return [self.cache[d.as_tuple()] for d in designs]

    def score(self, m: Metrics):
        if self.settings.multi_objective:
            dead = not feasible(m.status, m.stepping_ok)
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
        self.record_rows(ga.generations_completed, ga.population)

    def record_rows(self, gen: int, rows) -> None:
        if self.history and self.history[-1].generation >= gen:
            return
        designs = self.space.designs(rows)
        metrics = self.metrics_of(designs)
        if self.settings.multi_objective:
            obj = np.array([self.score(m) for m in metrics], float)
            alive = obj.any(axis=1)
            live = obj[alive]
            self.fronts.append(live[pareto_mask(live)] if len(live) else np.zeros((0, obj.shape[1])))
            fit = obj.sum(axis=1)
        else:
            fit = np.array([m.fitness(self.settings.fitness) for m in metrics])
        dead = int(sum(not feasible(m.status, m.stepping_ok) for m in metrics))
        i = int(np.argmax(fit))
        if self.best_all is None or fit[i] > self.best_all[0]:
            self.best_all = (float(fit[i]), designs[i])
            self.best_gen = gen
        g = Generation(generation=gen, best_fitness=float(fit[i]), mean_fitness=float(fit.mean()),
                       total_fitness=float(fit.sum()), dead=dead, evaluations=len(self.cache),
                       best_design=designs[i].as_dict())
        self.history.append(g)
        self.populations.append((np.array(rows, float), fit))
        if len(self.history) >= 2 and self.settings.stall_tolerance is not None:  # the paper's stage 1
            prev = self.history[-2].total_fitness
            rel = abs(g.total_fitness - prev) / abs(prev) if prev else math.inf
            self.stall = self.stall + 1 if rel < self.settings.stall_tolerance else 0
        if self.progress:
            self.progress(g)
        if self.on_population:
            self.on_population(g, designs, fit)

    def should_stop(self, gen: int) -> bool:
        """Paper mode: stage 1 (flat total fitness); default mode: no improvement of the best for `patience`."""
        s = self.settings
        if s.multi_objective:
            return False
        flat = self.stall >= s.stall_generations if s.paper else s.patience and gen - self.best_gen >= s.patience
        if flat:
            self.stopped_at = gen
        return bool(flat)

    def on_fitness(self, ga, fitness):
        if ga.generations_completed == 0:
            self.record(ga)

    def on_generation(self, ga):
        self.record(ga)
        return "stop" if self.should_stop(ga.generations_completed) else None

    # -- the PyGAD instance ------------------------------------------------------------------------
    def build(self) -> pygad.GA:
        s = self.settings
        gene_space = [list(g.levels) if g.discrete else {"low": g.low, "high": g.high} for g in self.space.genes]
        ga = pygad.GA(
            num_generations=s.last_generation, num_parents_mating=s.population, sol_per_pop=s.population,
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

    def run_ga(self) -> None:
        self.ga.run()
        self.record(self.ga)  # a one-population run: PyGAD evaluates it without calling on_fitness

    # -- differential evolution (scipy), one batched evaluation per generation --------------------
    def run_de(self) -> None:
        """scipy.optimize.differential_evolution, vectorised: level genes are integer level indices
        (integrality), continuous genes their interval; dead members score 0. Deterministic in the
        seed, so a resume replays it from the cache."""
        from scipy.optimize import differential_evolution
        from scipy.stats import qmc

        s, genes = self.settings, self.space.genes
        levels = [np.asarray(g.levels, float) if g.discrete else None for g in genes]
        bounds = [(0, len(lv) - 1) if lv is not None else (g.low, g.high) for g, lv in zip(genes, levels)]
        u = qmc.LatinHypercube(d=len(genes), seed=s.seed).random(s.population)
        init = np.column_stack([np.minimum(np.floor(u[:, j] * len(lv)), len(lv) - 1) if lv is not None else
                                g.low + u[:, j] * (g.high - g.low) for j, (g, lv) in enumerate(zip(genes, levels))])

        def values(x) -> np.ndarray:
            x = np.atleast_2d(x)
            return np.column_stack([lv[np.clip(np.rint(x[:, j]).astype(int), 0, len(lv) - 1)] if lv is not None
                                    else x[:, j] for j, lv in enumerate(levels)])

        def energies(xt):  # (genes, S) -> (S,), minimised
            rows = values(xt.T)
            fit = np.array([self.score(m) for m in self.metrics_of(self.space.designs(rows))], float)
            if not self.history:
                self.record_rows(0, rows)
            return -fit

        def callback(intermediate_result) -> bool:
            gen = self.history[-1].generation + 1
            self.record_rows(gen, values(intermediate_result.population))
            return self.should_stop(gen)

        # scipy's own stop (std of the energies <= atol + tol |mean|) is off: a wholly dead or collapsed
        # population has equal energies; the cap and `patience` stop a run, as they do the GA.
        differential_evolution(energies, bounds, strategy=s.de_strategy, maxiter=s.last_generation, tol=0.0,
                               atol=-1.0, mutation=s.de_mutation, recombination=s.de_recombination, rng=s.seed,
                               callback=callback, polish=False, init=init, updating="deferred", vectorized=True,
                               integrality=[lv is not None for lv in levels])

    # -- checkpoints -------------------------------------------------------------------------------
    def checkpoint(self, path: str | Path) -> None:
        ga = self.ga
        hooks = (ga.fitness_func, ga.on_fitness, ga.on_generation) if ga else None
        if ga:
            ga.fitness_func = ga.on_fitness = ga.on_generation = None
        try:
            state = {k: v for k, v in self.__dict__.items()
                     if k not in ("ga", "progress", "on_population", "evaluator", "twin")}
            twin = self.twin
            blob = cloudpickle.dumps({"version": CHECKPOINT_VERSION, "xml": twin.xml if twin else None,
                                      "where": twin.where if twin else None, "files": twin.files if twin else None,
                                      "loads": _load_cases(self.evaluator), "state": state, "ga": ga})
        finally:
            if ga:
                ga.fitness_func, ga.on_fitness, ga.on_generation = hooks
        atomic_write_bytes(path, blob)

    # -- the result --------------------------------------------------------------------------------
    def _paper_best(self) -> tuple[float, Design, dict]:
        """The paper's two-stage rule: stage 1 -> the best of the last generation; stage 2 -> the best of all."""
        s = self.settings
        if self.stopped_at is not None:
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
        return best_fit, best, termination

    def _default_best(self) -> tuple[float, Design, dict]:
        """The best design ever evaluated (the first of equals); NSGA-II: the best sum of objectives."""
        s = self.settings
        if s.multi_objective:
            best_fit, best = self.best_all
        else:
            keys = list(self.cache)
            fit = np.array([self.cache[k].fitness(s.fitness) for k in keys])
            i = int(np.argmax(fit))
            best_fit, best = float(fit[i]), Design.of(self.space.base.names, keys[i])
        gen = self.history[-1].generation if self.history else 0
        if self.stopped_at is not None:
            rule, reason = "patience", f"the best design did not improve for {s.patience} generations"
        elif gen >= s.last_generation:
            rule, reason = "cap", "generation cap reached"
        else:
            rule, reason = "interrupted", "interrupted"
        termination = {"rule": rule, "generation": gen, "populations_evaluated": len(self.history),
                       "reason": reason + "; best design of all evaluated"}
        return best_fit, best, termination

    def result(self) -> GAResult:
        s = self.settings
        best_fit, best, termination = self._paper_best() if s.paper else self._default_best()
        pareto = self.pareto() if s.multi_objective else None
        return GAResult(best_design=best, best_metrics=self.metrics_of([best])[0], best_fitness=best_fit,
                        history=list(self.history), termination=termination, evaluations=len(self.cache),
                        settings=s, space=self.space, machine=self.machine, profile=self.profile,
                        windows=self.windows, options=self.options, twin=self.twin, pareto=pareto,
                        populations=list(self.populations), fronts=list(self.fronts) if s.multi_objective else None,
                        best_evaluation=list(self.cache).index(best.as_tuple()) + 1,
                        statuses=dict(collections.Counter(m.status for m in self.cache.values())))

    def pareto(self) -> list[dict]:
        """Non-dominated feasible designs among everything evaluated."""
        names = self.space.base.names
        items = [(Design.of(names, k), m) for k, m in self.cache.items() if feasible(m.status, m.stepping_ok)]
        if not items:
            return []
        obj = np.array([self.score(m) for _, m in items])
        keep = pareto_mask(obj)
        front = [dict(design=d.as_dict(), objectives=dict(zip(self.settings.objectives, map(float, o))),
                      span_tr_m=m.span_tr_m, span_st_m=m.span_st_m, radial_max_mm=m.radial_max_mm,
                      stepping_margin_N=m.stepping_margin_N)
                 for (d, m), o, k in zip(items, obj, keep) if k]
        return sorted(front, key=lambda r: -r["objectives"][self.settings.objectives[0]])


def _load_cases(evaluator):
    """The load cases an evaluator runs, whole (a resume under other contents is refused), or None."""
    loads = getattr(evaluator, "loads", None)
    return loads.cases if loads is not None else None


def optimize(twin: TwinModel, space: DesignSpace, settings: GASettings | None = None,
             machine: Machine | None = None, profile: SpinProfile | None = None,
             windows: Windows | None = None, options: SimOptions | None = None,
             checkpoint: str | Path | None = None, resume: str | Path | None = None,
             progress: Callable[[Generation], None] | None = None,
             evaluator: Evaluator | Callable[[list[Design]], list[Scored]] | None = None,
             on_population: Callable[[Generation, list, np.ndarray], None] | None = None) -> GAResult:
    """Run the optimiser; returns the result. On Ctrl-C/SIGTERM raises Interrupted with the partial result.

    checkpoint: written atomically after every generation. resume: a checkpoint to continue from
    (its settings, space, machine, profile and cache are used; the run ends where an
    uninterrupted one would, bit for bit; a DE run is replayed from the cache, nothing simulated
    twice). evaluator, the one extension point: an Evaluator (twin.evaluation.evaluator: e.g.
    DaskBackend, or one wrapped for a load set) that runs each generation's new designs, with results
    identical to local ones; or a callable list[Design] -> one Scored result each, which replaces
    the simulation altogether (twin.evaluation.designs.DesignEvaluator for profile genes and load
    sets; tests, surrogates, twin.studies.truth.Lookup). None: this process.
    on_population(generation, designs, fitness): called after each generation with its population
    (a list of Design) and their fitness, e.g. to stream it into a live view.
    """
    if resume is not None:
        data = load_checkpoint(resume)
        twin = TwinModel(data["xml"], data["where"], data.get("files")) if data["xml"] is not None else None
        run = _Run.__new__(_Run)
        run.__dict__.update(data["state"])
        run.twin, run.evaluator, run.progress, run.ga = twin, evaluator, None, None
        if run.settings.method == "de":
            run.restart()
        else:
            run.attach(data["ga"])
            if run.stopped_at is not None or run.ga.generations_completed >= run.settings.last_generation:
                return run.result()
            run.ga.num_generations = run.settings.last_generation - run.ga.generations_completed
    else:
        settings = settings or GASettings()
        profile = profile or SpinProfile()
        windows = windows or Windows.for_profile(profile)  # the library's default, as the CLI's
        windows.check(profile)
        machine = machine or (default_machine(twin) if twin is not None else None)
        if twin is not None:  # one line now, not a traceback from inside the first generation
            twin.check_space(space, machine, (options or SimOptions()).beyond_declared)
            runner_for(twin, options or SimOptions())  # an engine that cannot run this model says so
        run = _Run(twin, space, settings, machine, profile, windows, options or SimOptions(), evaluator)
        if settings.method == "ga":
            run.attach(run.build())
    run.progress = progress
    run.on_population = on_population
    if checkpoint is not None:
        user_progress = run.progress

        def progress_and_save(g: Generation) -> None:
            if user_progress:
                user_progress(g)
            run.checkpoint(checkpoint)

        run.progress = progress_and_save

    try:
        with sigterm_as_interrupt():
            run.run_de() if run.settings.method == "de" else run.run_ga()
    except KeyboardInterrupt:
        raise Interrupted(run.result() if run.history else None) from None
    return run.result()
