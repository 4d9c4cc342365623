"""Design optimisation on one batched evaluation per generation: PyGAD's GA (the default, tuned by
scripts/optimizer_benchmark.py; or the paper's GA of docs/paper.md, `mode="paper"`), NSGA-II,
or scipy's differential evolution (`method="de"`).

PyGAD and scipy stay inside this module: they propose gene vectors, twin.evaluate simulates each new
design once (a cache keyed by the exact design), and the rules are applied here: dead members
(stepping constraint violated, or a diverged run) score 0, the lowest fitness there is.

Two modes:
- default: tournament selection, SBX crossover, polynomial mutation, the best half kept, and twin's own moves
  (twin.studies.optimize.search): every child a design not simulated before, so a run spends a
  budget of population x generations simulations; once the best stalls, a batched coordinate
  search polishes it inside that budget. The run stops when the budget is spent or the best has not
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

import numpy as np
import pygad

from twin.core.design import Design
from twin.core.interrupt import sigterm_as_interrupt
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Scored, Windows, feasible
from twin.core.profiles import SpinProfile
from twin.core.space import DesignSpace
from twin.evaluation.evaluator import Evaluator
from twin.evaluation.local import evaluate
from twin.model.twin_model import TwinModel, default_machine
from twin.sim.simulation import SimOptions, runner_for
from twin.core.errors import InputError
from twin.studies.optimize import search
from twin.studies.optimize.checkpoint import Checkpoint, load_checkpoint, write_checkpoint
from twin.studies.optimize.results import GAResult, Generation, Interrupted, pareto_mask
from twin.studies.optimize.settings import GASettings, OBJECTIVES, PM_ETA, SBX_ETA


class _Run:
    """State of one run (GA or DE): what it simulated (the cache, in order), what it recorded, and the hooks."""

    def __init__(self, twin: TwinModel, space: DesignSpace, settings: GASettings, machine: Machine,
                 profile: SpinProfile, windows: Windows, options: SimOptions, evaluator=None):
        self.twin, self.space, self.settings = twin, space, settings
        self.machine, self.profile, self.windows, self.options = machine, profile, windows, options
        self.evaluator = evaluator
        self.cache: dict[tuple[float, ...], Metrics] = {}
        # A resume replays the run: the checkpoint's results, taken as the run asks for each design again,
        # and the generations it recorded, each checked as the replay records it again.
        self.replay: dict[tuple[float, ...], Metrics] = {}
        self.expected: list[dict] = []
        self.source: str | None = None
        self.progress: Callable[[Generation], None] | None = None
        self.on_population: Callable[[Generation, list, np.ndarray], None] | None = None
        self.after_generation: Callable[[], None] | None = None
        self.ga: pygad.GA | None = None
        self.history: list[Generation] = []
        self.populations: list[tuple[np.ndarray, np.ndarray]] = []
        self.fronts: list[np.ndarray] = []
        self.best_all: tuple[float, Design] | None = None
        self.best_gen = 0  # the generation that last improved best_all
        self.stall = 0
        self.stopped_at: int | None = None
        self.stop_rule: str | None = None  # why a default-mode run stopped before its cap: patience, budget, exhausted
        self.polish_log: list[dict] = []
        self.polished: set[tuple[float, ...]] = set()
        self.covered: set[tuple[float, ...]] = set()  # every design a polish started from or looked at
        self.last_polish: int | None = None
        self.rng = np.random.default_rng(settings.seed)  # the fresh-children repairs'
        self.limit = settings.budget if settings.budget is not None else math.inf

    def key(self, row) -> tuple[float, ...]:
        return self.space.design(row).as_tuple()

    def seen(self, row) -> bool:
        return self.key(row) in self.cache

    def spent(self) -> int:
        return len(self.cache)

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
        n = len(self.history)
        if n < len(self.expected) and g.as_dict() != self.expected[n]:
            raise InputError(f"checkpoint {self.source!r} does not replay: its generation {self.expected[n]['generation']} "
                             "differs from the one its own settings and results give again (the file was edited, "
                             "or written by another version of twin or PyGAD): start the run again")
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
        """Paper mode: stage 1 (flat total fitness); default mode: no improvement of the best for
        `patience`, the budget spent, or a grid with no design left to simulate."""
        s = self.settings
        if s.fresh and self.spent() >= s.budget:
            rule = "budget"
        elif s.fresh and self.space.size() <= self.spent():
            rule = "exhausted"
        elif s.multi_objective:
            rule = None
        elif s.paper:
            rule = "stage 1" if self.stall >= s.stall_generations else None
        else:
            rule = "patience" if s.patience and gen - self.best_gen >= s.patience else None
        if rule is not None:
            self.stopped_at, self.stop_rule = gen, rule
        return rule is not None

    def on_fitness(self, ga, fitness):
        if ga.generations_completed == 0:
            self.record(ga)
            if self.after_generation:
                self.after_generation()

    def on_generation(self, ga):
        self.record(ga)
        gen = ga.generations_completed
        s = self.settings
        # polish once the best stalls, and (a best not polished yet) before the last generation's budget goes
        last = self.limit - self.spent() < 2 * s.population
        if (s.polish_after and not s.multi_objective and (gen - self.best_gen >= s.polish_after or last)
                and self.spent() < self.limit):
            self.polish(ga, gen)
        if s.multi_objective and s.fresh and self.limit - self.spent() < search.FRONT_GENERATIONS * s.population:
            self.polish_front(gen)
        if self.after_generation:
            self.after_generation()
        return "stop" if self.should_stop(gen) else None

    # -- the default GA's fresh children and polish -----------------------------------------------
    def on_mutation(self, ga, offspring) -> None:
        """Every child a design not simulated before (in place); past the budget, a copy of the
        population's best (already simulated, so it costs nothing)."""
        room = self.settings.budget - self.spent()
        size = self.space.size()
        taken: set[tuple[float, ...]] = set()
        best = np.array(ga.population[int(np.argmax(self._scalar(ga.last_generation_fitness)))], float)
        for i in range(len(offspring)):
            row = np.asarray(offspring[i], float)
            if len(taken) >= room:
                offspring[i] = best
                continue
            k = self.key(row)
            if k in self.cache or k in taken:
                left = None if size == math.inf else int(size - self.spent() - len(taken))
                row = search.fresh_row(self.space, row, lambda r: self.seen(r) or self.key(r) in taken, self.rng,
                                       left)
                if row is None:  # nothing left on the grid: the run ends after this generation
                    offspring[i] = best
                    room = len(taken)
                    continue
                offspring[i] = row
                k = self.key(row)
            taken.add(k)

    @staticmethod
    def _scalar(fitness) -> np.ndarray:
        f = np.asarray(fitness, float)
        return f.sum(axis=1) if f.ndim == 2 else f

    def polish_front(self, gen: int) -> None:
        """NSGA-II's last budget on the front: the one-gene neighbours of every non-dominated feasible
        design simulated so far, a batch at a time, while they add to it and the budget lasts."""
        start = self.spent()
        while self.spent() < self.limit:
            names = self.space.base.names
            items = [(k, m) for k, m in self.cache.items() if feasible(m.status, m.stepping_ok)]
            if not items:
                break
            obj = np.array([self.score(m) for _, m in items], float)
            front = [self.space.vector(Design.of(names, k)) for (k, _), keep in zip(items, pareto_mask(obj)) if keep]
            steps = search.first_steps(self.space)
            rows = [r for c in front for r in search.neighbours(self.space, c, steps) if not self.seen(r)]
            if not rows and all(g.discrete for g in self.space.genes):  # then the two-gene moves
                rows = [r for c in front for r in search.pair_neighbours(self.space, c) if not self.seen(r)]
            rows = list({self.key(r): r for r in rows}.values())[:int(min(self.limit - self.spent(), 1e9))]
            if not rows:
                break
            self.metrics_of(self.space.designs(rows))
        self.polish_log.append({"generation": gen, "front": True, "simulated": self.spent() - start})

    def polish(self, ga, gen: int) -> None:
        """Coordinate search from the best design ever simulated, one batch of its neighbours at a time,
        while the budget lasts: on to the best neighbour that beats it; when none does, a grid tries
        the two-gene moves once (then it is done), a range halves its step until it is below
        POLISH_MIN_STEP. The result goes back into the GA's population in place of its worst member.

        A restart (polish_restarts), once the best is a finished polish's end: the climb starts instead from
        the best design simulated that no polish has started from or looked at (another basin: the
        best two designs of a grid can be local optima apart, every design between them worse), at most
        once every polish_after generations; a climb that steps onto a finished polish's end stops there."""
        s, space = self.settings, self.space
        fit0, best = self.best_all
        restart = best.as_tuple() in self.polished
        if restart:
            if not s.polish_restarts or (self.last_polish is not None and gen - self.last_polish < s.polish_after):
                return
            rest = [(f, k) for k, m in self.cache.items() if k not in self.covered and (f := m.fitness(s.fitness)) > 0]
            if not rest:
                return
            fit, k_start = max(rest, key=lambda r: r[0])  # the first of equals, in the order simulated
            centre = space.vector(Design.of(space.base.names, k_start))
        else:
            centre, fit = space.vector(best), fit0
        steps, f_start = search.first_steps(space), fit
        self.last_polish = gen
        self.covered.add(space.design(centre).as_tuple())
        start, done, pairs = self.spent(), False, False
        grid = all(g.discrete for g in space.genes)
        while self.spent() < self.limit:
            rows = search.pair_neighbours(space, centre) if pairs else search.neighbours(space, centre, steps)
            room = int(min(self.limit - self.spent(), len(rows)))
            allowed = set(list(dict.fromkeys(self.key(r) for r in rows if not self.seen(r)))[:room])
            rows = [r for r in rows if self.seen(r) or self.key(r) in allowed]
            if not rows and not (grid and s.polish_pairs and not pairs):
                done = True
                break
            if not rows:
                pairs = True
                continue
            scores = [m.fitness(s.fitness) for m in self.metrics_of(space.designs(rows))]
            self.covered.update(self.key(r) for r in rows)
            i = int(np.argmax(scores))
            if scores[i] > fit:
                centre, fit, pairs = rows[i], float(scores[i]), False
                if self.key(centre) in self.polished:  # a climb onto a finished polish's end: it ends there
                    done = True
                    break
                continue
            if grid and s.polish_pairs and not pairs:
                pairs = True
                continue
            if search.steps_done(space, steps / 2) or grid:
                done = True
                break
            steps = steps / 2
        if done:
            self.polished.add(space.design(centre).as_tuple())
        self.polish_log.append({"generation": gen, "restart": restart, "from_fitness": f_start, "to_fitness": fit,
                                "best_before": fit0, "simulated": self.spent() - start, "done": done})
        if fit > fit0:
            self.best_all, self.best_gen = (fit, space.design(centre)), gen
            f = np.asarray(ga.last_generation_fitness, float)
            worst = int(np.argmin(f))
            ga.population[worst] = centre
            f[worst] = fit
            ga.last_generation_fitness = f

    # -- the PyGAD instance ------------------------------------------------------------------------
    def build(self) -> pygad.GA:
        s = self.settings
        gene_space = [list(g.levels) if g.discrete else {"low": g.low, "high": g.high} for g in self.space.genes]
        size = s.population
        fresh = {}
        if s.fresh:
            # population distinct designs, then the elite's places filled by copies (simulated once), so that
            # every generation after the first breeds `population` children beside the elite
            first = search.initial_population(self.space, s.population, s.seed, self.key)
            size = s.population + s.elitism
            init = np.concatenate([first, first[np.arange(size - len(first)) % len(first)]])
            fresh = dict(initial_population=init, on_mutation=self.on_mutation)
        ga = pygad.GA(
            num_generations=s.last_generation, num_parents_mating=size, sol_per_pop=size,
            num_genes=len(self.space.genes), gene_space=gene_space, gene_type=float,
            fitness_func=self.fitness_batch, fitness_batch_size=size,
            parent_selection_type="nsga2" if s.multi_objective else s.selection,
            keep_elitism=s.elitism, keep_parents=0, crossover_type=s.crossover,
            crossover_probability=s.crossover_probability, mutation_type=s.mutation,
            mutation_probability=s.mutation_probability, random_seed=s.seed, suppress_warnings=True,
            sbx_crossover_eta=SBX_ETA, polynomial_mutation_eta=PM_ETA,
            on_fitness=self.on_fitness, on_generation=self.on_generation, **fresh)
        self.ga = ga
        return ga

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
                if self.after_generation:
                    self.after_generation()
            return -fit

        def callback(intermediate_result) -> bool:
            gen = self.history[-1].generation + 1
            self.record_rows(gen, values(intermediate_result.population))
            if self.after_generation:
                self.after_generation()
            return self.should_stop(gen)

        # scipy's own stop (std of the energies <= atol + tol |mean|) is off: a wholly dead or collapsed
        # population has equal energies; the cap and `patience` stop a run, as they do the GA.
        differential_evolution(energies, bounds, strategy=s.de_strategy, maxiter=s.last_generation, tol=0.0,
                               atol=-1.0, mutation=s.de_mutation, recombination=s.de_recombination, rng=s.seed,
                               callback=callback, polish=False, init=init, updating="deferred", vectorized=True,
                               integrality=[lv is not None for lv in levels])

    # -- checkpoints -------------------------------------------------------------------------------
    def checkpoint_data(self) -> Checkpoint:
        """Everything that makes the run, and everything it simulated (a replay's unread part after the rest)."""
        t = self.twin
        loads = _load_cases(self.evaluator)
        return Checkpoint(settings=self.settings, space=self.space, machine=self.machine, profile=self.profile,
                          windows=self.windows, options=self.options,
                          cache=list({**self.cache, **self.replay}.items()),
                          history=[g.as_dict() for g in self.history] + self.expected[len(self.history):],
                          model=(t.xml, t.where, t.files) if t is not None else None,
                          loads=tuple(loads) if loads is not None else None)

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
        reasons = {"patience": f"the best design did not improve for {s.patience} generations",
                   "budget": f"the budget of {s.budget} simulations is spent",
                   "exhausted": "every design of the space has been simulated"}
        if self.stop_rule is not None:
            rule, reason = self.stop_rule, reasons[self.stop_rule]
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
                        budget=s.budget, polish=list(self.polish_log) if s.polish_after else None,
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

    checkpoint: a JSON file (twin.studies.optimize.checkpoint) written atomically after every
    generation. resume: a checkpoint to continue from: its settings, space, machine, profile and
    results are used, and the run is replayed from its seed, each design taken from the file as the
    run asks for it (nothing simulated twice, each recorded generation checked), so it ends where an
    uninterrupted one would, bit for bit. evaluator, the one extension point: an Evaluator (twin.evaluation.evaluator: e.g.
    DaskBackend, or one wrapped for a load set) that runs each generation's new designs, with results
    identical to local ones; or a callable list[Design] -> one Scored result each, which replaces
    the simulation altogether (twin.evaluation.designs.DesignEvaluator for profile genes and load
    sets; tests, surrogates, twin.studies.truth.Lookup). None: this process.
    on_population(generation, designs, fitness): called after each generation with its population
    (a list of Design) and their fitness, e.g. to stream it into a live view.
    """
    if resume is not None:
        ck = load_checkpoint(resume)
        run = _Run(ck.twin(), ck.space, ck.settings, ck.machine, ck.profile, ck.windows, ck.options, evaluator)
        run.replay, run.expected, run.source = dict(ck.cache), ck.history, str(resume)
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
    if run.settings.method == "ga":
        run.build()
    run.progress = progress
    run.on_population = on_population
    if checkpoint is not None:
        same = resume is not None and Path(checkpoint).resolve() == Path(resume).resolve()

        def save() -> None:
            if not (same and run.replay):  # while a replay reads its own file, that file already holds it all
                write_checkpoint(checkpoint, run.checkpoint_data())

        run.after_generation = save

    try:
        with sigterm_as_interrupt():
            run.run_de() if run.settings.method == "de" else run.run_ga()
            if run.after_generation:
                run.after_generation()
    except KeyboardInterrupt:
        raise Interrupted(run.result() if run.history else None) from None
    return run.result()
