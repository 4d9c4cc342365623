"""Optimisers side by side at equal simulations: twin's default GA, its DE and the paper's GA against
Optuna (TPE, and its CMA-ES sampler), pymoo's GA and the `cma` package, on grids small enough to
simulate every design once, and on the semi-active model's nine genes as a continuous space.

    .venv/bin/pip install -e '.[bench]'                                   # optuna, pymoo, cma (benchmark only)
    .venv/bin/python scripts/optimizer_benchmark.py                       # everything: grids, NSGA-II, continuous
    .venv/bin/python scripts/optimizer_benchmark.py --truth-only          # just the grids' truth (cached)
    .venv/bin/python scripts/optimizer_benchmark.py --tune                # the twin variants the defaults came from
    .venv/bin/python scripts/optimizer_benchmark.py --grid washer2d-rig-900 --seeds 4 --no-continuous
    .venv/bin/python scripts/optimizer_benchmark.py --quick --out DIR   # seconds (the tests): twin's methods alone

Every method gets the same budget in simulations (population x generations designs, each simulated
once: a design a method asks for again costs nothing) and is read at that budget: its rank is the
place of the best design among its first `budget` simulations among the grid's feasible designs
(1 = the optimum). Every design of each grid is simulated once (twin.studies.sweep.run_sweep,
resumable) into --truth-dir; the runs then look their designs up (twin.studies.truth.Lookup), so
they cost no further simulation. Random search is the floor, by its exact rank distribution
(twin.studies.truth.RandomSearch). On the continuous space the truth is the best design of a 10x
budget of every method, and a run's score is its gap to it (%); those runs simulate, and each
finished run is kept in --truth-dir (a rerun continues). NSGA-II: twin's against pymoo's, by the
hypervolume of the feasible front of each run's simulations, as a share of the grid's own front.

Grids (washer2d at 12 s unless said; GRIDS below). Tuning grids, which chose the defaults: the paper's
six genes at 4 levels (4^6 = 4,096) with the rig machine at 900 and at 1200 rpm and with the paper-sim
machine at 900 rpm, five genes at 4 levels with xd fixed at 1200 rpm (1,024), and washer2d_semiactive's
seven of its nine declared genes at 3 levels (2,187; xd and off fixed). Held out, run only after the
defaults were fixed: washer2d_sidemotor's six declared genes at 3 levels (729), washer2d's four anchors at
6 levels on the paper-sim machine at 1000 rpm (1,296), five genes at 5 levels at 800 rpm (3,125). Writes
recordings/optimizer_benchmark.{md,json,png} (--tune: recordings/optimizer_tuning.{md,json}; --out DIR
elsewhere).

Size: 8 grids x 9 methods x 10 seeds at 192 simulations, NSGA-II 8 x 2 x 10, the continuous space 6
methods x --continuous-seeds runs at 192 and 6 at 1,920 simulations. On the shared 2-core machine: the
grids' truth about 63 min (20,649 designs; the 1200 rpm grids repeat each run at half the step), the grid
runs tens of minutes (Optuna's samplers most of it), the continuous runs 12 s a run at 192 simulations;
every finished run is kept, and a run with everything kept takes about 3 minutes (NSGA-II and the
test's small grid run again).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from twin import load_model
from twin.cli.common import default_machine
from twin.core.design import Design
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Windows, feasible
from twin.core.output import atomic_write_text, write_json
from twin.core.profiles import SpinProfile
from twin.core.space import DesignSpace, Gene
from twin.evaluation.local import evaluate
from twin.studies import sweep as sweep_mod
from twin.studies.optimize import GASettings, optimize
from twin.studies.truth import Lookup, RandomSearch, Ranking, fitness_column

ROOT = Path(__file__).resolve().parent.parent


@dataclasses.dataclass(frozen=True)
class Grid:
    """A reduced design grid on one model, machine and spin speed: the model's declared variables (less
    `fixed`, which stay at the model's design) at `levels` evenly spaced levels over their ranges."""

    name: str
    model: str
    machine: str | None  # None: the CLI default (rig on the shipped models)
    rpm: float
    levels: int = 4
    fixed: tuple[str, ...] = ()
    role: str = "held out"  # "tuning": the defaults were chosen on it

    def space(self, twin) -> DesignSpace:
        genes = tuple(Gene(g.name, g.low, g.high, tuple(np.linspace(g.low, g.high, self.levels)))
                      for g in twin.space().genes if g.name not in self.fixed)
        return DesignSpace(genes, twin.design, self.name)


GRIDS = {
    g.name: g for g in (
        Grid("washer2d-rig-900", "washer2d", None, 900.0, role="tuning"),
        Grid("washer2d-rig-1200", "washer2d", None, 1200.0, role="tuning"),
        Grid("washer2d-papersim-900", "washer2d", "paper-sim", 900.0, role="tuning"),
        Grid("washer2d-rig-1200-xd", "washer2d", None, 1200.0, fixed=("xd",), role="tuning"),
        Grid("semiactive-3x7", "washer2d_semiactive", None, 900.0, levels=3, fixed=("xd", "off"), role="tuning"),
        # held out: chosen before any run on them, and run only after the defaults were fixed
        Grid("sidemotor-3x6", "washer2d_sidemotor", None, 900.0, levels=3),
        Grid("washer2d-papersim-1000-6x4", "washer2d", "paper-sim", 1000.0, levels=6, fixed=("k", "c")),
        Grid("washer2d-rig-800-5x5", "washer2d", None, 800.0, levels=5, fixed=("zd",)),
    )
}
QUICK_GRID = Grid("washer2d-rig-900-2levels", "washer2d", None, 900.0, levels=2, role="quick")  # 64 designs
QUICK_METHODS = ("twin default", "twin DE", "twin paper GA", "twin previous default", "twin first default")
# The test's grid (tests/test_optimizer_methods.py): three genes at three levels, 6 s runs, 27 designs.
SMALL = dict(genes=("k", "c", "zd"), levels=3, duration_s=6.0, windows=((0.0, 3.0), (4.0, 6.0)), population=4,
             generations=3, seeds=16)


def truth(grid: Grid, out_dir: Path, progress: bool = True):
    """(columns, space, machine): every design of the grid simulated once, cached in out_dir."""
    twin = load_model(grid.model)
    machine = default_machine(twin, grid.machine)
    space = grid.space(twin)
    plan = sweep_mod.grid_plan(space, (), machine, label=grid.name)
    out = out_dir / f"optbench_{grid.name}.csv"
    t0 = time.perf_counter()
    res = sweep_mod.run_sweep(twin, plan, out, profile=SpinProfile(rpm=grid.rpm), windows=Windows(),
                              progress=progress)
    if res.evaluated:
        print(f"{grid.name}: {res.evaluated:,} designs simulated in {time.perf_counter() - t0:.0f} s -> {out}",
              file=sys.stderr)
    return res.columns, space, machine


# A kept run of one of twin's methods is keyed by the optimiser's code as well, so that a change to it runs
# them again (they take seconds on a grid); the foreign optimisers' runs are kept across such changes.
TWIN_CODE = hashlib.sha256(b"".join(f.read_bytes() for f in sorted(
    (ROOT / "src" / "twin" / "studies" / "optimize").glob("*.py")))).hexdigest()[:12]


def run_key(method: str, extra, population: int, generations: int, seed: int, grid: bool = True) -> str:
    key = f"{method}|{json.dumps(extra, sort_keys=True) + '|' if grid else ''}{population}x{generations}|{seed}"
    return key + f"|twin {TWIN_CODE}" if method.startswith("twin") else key


GUARD = 4  # a method that repeats designs gets up to GUARD x generations batches to spend its budget


# -- one evaluator for every method: each design simulated once, the budget counted -------------------------
class Spent(Exception):
    """The budget of simulations is spent."""


class Counter:
    """designs -> Metrics through `source`, each design once, in the order first asked; raises Spent
    (after simulating what the budget still allows) when a batch asks for more new designs than are left."""

    def __init__(self, source, budget: int):
        self.source, self.budget = source, budget
        self.cache: dict[tuple, Metrics] = {}
        self.order: list[Design] = []

    def __call__(self, designs: list[Design]) -> list[Metrics]:
        new = list({d.as_tuple(): d for d in designs if d.as_tuple() not in self.cache}.values())
        take = new[:max(0, self.budget - len(self.order))]
        if take:
            self.cache.update(zip((d.as_tuple() for d in take), self.source(take)))
            self.order += take
        if len(take) < len(new):
            raise Spent
        return [self.cache[d.as_tuple()] for d in designs]


def _codes(space: DesignSpace, x: np.ndarray) -> list[Design]:
    """Rows of level indices (a grid) or gene values (a range) -> designs."""
    x = np.atleast_2d(x)
    cols = []
    for j, g in enumerate(space.genes):
        if g.discrete:
            lv = np.asarray(g.levels, float)
            cols.append(lv[np.clip(np.rint(x[:, j]).astype(int), 0, len(lv) - 1)])
        else:
            cols.append(np.clip(x[:, j], g.low, g.high))
    return space.designs(np.column_stack(cols))


def _bounds(space: DesignSpace) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([0.0 if g.discrete else g.low for g in space.genes])
    hi = np.array([len(g.levels) - 1.0 if g.discrete else g.high for g in space.genes])
    return lo, hi


def _fit(counter: Counter, designs: list[Design], fitness: str = "f3") -> np.ndarray:
    return np.array([m.fitness(fitness) for m in counter(designs)], float)


# -- the methods: each runs until the budget is spent (or it ends), through the counter ----------------------
def run_twin(space, counter, population, generations, seed, **settings):
    optimize(None, space, GASettings(population=population, generations=generations, seed=seed, **settings),
             machine=Machine(), evaluator=counter)


def run_twin_until_spent(space, counter, population, generations, seed, **settings):
    """A twin method without a budget of its own (DE, the paper's GA): run long, read at the budget."""
    optimize(None, space, GASettings(population=population, generations=GUARD * generations, seed=seed, **settings),
             machine=Machine(), evaluator=counter)


def run_optuna(space, counter, population, generations, seed, sampler: str):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    if sampler == "tpe":
        s = optuna.samplers.TPESampler(seed=seed)
    else:
        s = optuna.samplers.CmaEsSampler(seed=seed, popsize=population, with_margin=all(g.discrete for g in space.genes))
    study = optuna.create_study(direction="maximize", sampler=s)
    lo, hi = _bounds(space)
    for _ in range(GUARD * generations):  # repeats cost nothing; a sampler that keeps repeating is stopped here
        trials = [study.ask() for _ in range(population)]
        x = np.array([[t.suggest_int(f"g{j}", 0, int(hi[j])) if g.discrete else t.suggest_float(f"g{j}", lo[j], hi[j])
                       for j, g in enumerate(space.genes)] for t in trials], float)
        f = _fit(counter, _codes(space, x))
        for t, v in zip(trials, f):
            study.tell(t, float(v))


def _pymoo_problem(space, n_obj=1):
    from pymoo.core.problem import Problem

    lo, hi = _bounds(space)
    grid = all(g.discrete for g in space.genes)
    return Problem(n_var=len(space.genes), n_obj=n_obj, n_ieq_constr=0 if n_obj == 1 else 1, xl=lo, xu=hi,
                   vtype=int if grid else float), grid


def _pymoo_operators(grid: bool) -> dict:
    if not grid:
        return {}
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.operators.repair.rounding import RoundingRepair
    from pymoo.operators.sampling.rnd import IntegerRandomSampling

    # pymoo's documented setting for integer variables
    return dict(sampling=IntegerRandomSampling(), crossover=SBX(prob=1.0, eta=3.0, vtype=float, repair=RoundingRepair()),
                mutation=PM(prob=1.0, eta=3.0, vtype=float, repair=RoundingRepair()))


def _pymoo_loop(algorithm, problem, evaluate_batch, generations, seed):
    from pymoo.core.evaluator import Evaluator
    from pymoo.problems.static import StaticProblem

    algorithm.setup(problem, termination=("n_gen", GUARD * generations), seed=seed, verbose=False)
    while algorithm.has_next():
        pop = algorithm.ask()
        out = evaluate_batch(pop.get("X"))
        Evaluator().eval(StaticProblem(problem, **out), pop)
        algorithm.tell(infills=pop)


def run_pymoo_ga(space, counter, population, generations, seed):
    from pymoo.algorithms.soo.nonconvex.ga import GA

    problem, grid = _pymoo_problem(space)
    algorithm = GA(pop_size=population, eliminate_duplicates=True, **_pymoo_operators(grid))
    _pymoo_loop(algorithm, problem, lambda x: {"F": -_fit(counter, _codes(space, x))[:, None]}, generations, seed)


def run_cma(space, counter, population, generations, seed):
    import cma

    lo, hi = _bounds(space)
    grid = all(g.discrete for g in space.genes)
    # a grid in level-index coordinates (each level an interval of width 1), a range scaled to [0, 1]
    low, high = (lo - 0.5 + 1e-9, hi + 0.5 - 1e-9) if grid else (np.zeros(len(lo)), np.ones(len(lo)))
    opts = {"popsize": population, "seed": seed + 1, "bounds": [list(low), list(high)], "verbose": -9,
            "maxfevals": GUARD * generations * population}
    if grid:
        opts["integer_variables"] = list(range(len(lo)))
    es = cma.CMAEvolutionStrategy(list((low + high) / 2), float(np.mean(high - low)) / 4, opts)
    while not es.stop():
        xs = es.ask()
        x = np.array(xs)
        f = _fit(counter, _codes(space, x if grid else lo + x * (hi - lo)))
        es.tell(xs, list(-f))


# twin's earlier defaults, pinned (so that they stay what they were when the defaults move on)
PREVIOUS = dict(selection="tournament", crossover="single_point", crossover_probability=0.85, mutation="random",
                mutation_probability=0.2, elitism=3, polish_after=2, polish_pairs=True, polish_restarts=False)
FIRST = dict(selection="tournament", crossover="single_point", crossover_probability=0.85, mutation="random",
             mutation_probability=0.2, elitism=1, fresh=False, polish_after=0, patience=0)

METHODS = {
    "twin default": lambda sp, c, p, g, s: run_twin(sp, c, p, g, s),
    "twin DE": lambda sp, c, p, g, s: run_twin_until_spent(sp, c, p, g, s, method="de"),
    "twin paper GA": lambda sp, c, p, g, s: run_twin_until_spent(sp, c, p, g, s, mode="paper", stall_tolerance=0.0),
    "twin previous default": lambda sp, c, p, g, s: run_twin(sp, c, p, g, s, **PREVIOUS),
    "twin first default": lambda sp, c, p, g, s: run_twin_until_spent(sp, c, p, g, s, **FIRST),
    "Optuna TPE": lambda sp, c, p, g, s: run_optuna(sp, c, p, g, s, "tpe"),
    "Optuna CMA-ES": lambda sp, c, p, g, s: run_optuna(sp, c, p, g, s, "cmaes"),
    "pymoo GA": run_pymoo_ga,
    "cma": run_cma,
}
FOREIGN = ("Optuna TPE", "Optuna CMA-ES", "pymoo GA", "cma")
CONTINUOUS_METHODS = ("twin default", "twin DE", *FOREIGN)

# Variants of twin's default GA (--tune), on the tuning grids: the previous default with the new moves one at a
# time, and SBX with polynomial mutation over elitism, the polish's trigger, its restarts and mutation.
_SBX = dict(crossover="sbx", mutation="polynomial", mutation_probability=1 / 6)
TUNING = {
    "previous default (single point, random 0.2, elitism 3, polish after 2)": PREVIOUS,
    "previous default, restarts": PREVIOUS | dict(polish_restarts=True),
    "previous default, polish after 1": PREVIOUS | dict(polish_after=1),
    "previous default, polish after 1, restarts": PREVIOUS | dict(polish_after=1, polish_restarts=True),
    **{f"SBX/PM 1/6, elitism {e}, polish after {pa}{', restarts' if r else ''}":
       _SBX | dict(elitism=e, polish_after=pa, polish_restarts=r)
       for pa in (1, 2) for r in (True, False) for e in (3, 4, 6, 8, 10, 12, 15)},
    "SBX/PM 1/6, elitism 8, polish after 3, restarts": _SBX | dict(elitism=8, polish_after=3, polish_restarts=True),
    "SBX/PM 1/6, elitism 8, no polish": _SBX | dict(elitism=8, polish_after=0),
    "SBX/PM 0.1, elitism 8, polish after 1, restarts": _SBX | dict(elitism=8, polish_after=1, polish_restarts=True,
                                                                   mutation_probability=0.1),
    "SBX/PM 0.25, elitism 8, polish after 1, restarts": _SBX | dict(elitism=8, polish_after=1, polish_restarts=True,
                                                                    mutation_probability=0.25),
    "SBX (Pc 1)/PM 1/6, elitism 8, polish after 1, restarts": _SBX | dict(elitism=8, polish_after=1,
                                                                          polish_restarts=True,
                                                                          crossover_probability=1.0),
}


def run_one(method, space, source, population, generations, seed, extra=None) -> list[Design]:
    """The designs one run simulated, in order, at most population x generations of them."""
    counter = Counter(source, population * generations)
    try:
        if extra is not None:
            run_twin(space, counter, population, generations, seed, **extra)
        else:
            METHODS[method](space, counter, population, generations, seed)
    except Spent:
        pass
    return counter.order


def grid_runs(cols, space, ranking: Ranking, methods: dict, population, generations, seeds,
              store: Path | None = None) -> dict:
    """Per method, per seed: the rank of the best design after each simulation. store: a JSON file of
    finished runs (a rerun, or another process on the same grid, takes them from it)."""
    lookup = Lookup(cols, space)
    out = {}
    for label, (method, extra) in methods.items():
        t0 = time.perf_counter()
        curves = []
        for seed in seeds:
            key = run_key(method, extra, population, generations, seed)
            done = json.loads(store.read_text()) if store is not None and store.exists() else {}
            if key not in done:
                order = run_one(method, space, lookup, population, generations, seed, extra)
                done = json.loads(store.read_text()) if store is not None and store.exists() else {}
                done[key] = ranking.best_after(lookup.rows(order)).tolist()
                if store is not None:
                    atomic_write_text(store, json.dumps(done))
            curves.append(done[key])
        out[label] = curves
        print(f"    {label}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return out


def summarise(curves: list[list[int]], budget: int, rs: RandomSearch) -> dict:
    ranks = np.array([c[min(budget, len(c)) - 1] for c in curves])
    used = np.array([min(budget, len(c)) for c in curves])
    return {"median_rank": float(np.median(ranks)), "worst_rank": int(ranks.max()), "top10": int((ranks <= 10).sum()),
            "top1": int((ranks == 1).sum()),
            "runs": len(ranks), "simulations_mean": float(used.mean()), "ranks": ranks.tolist(),
            "p_random_as_good": float(np.mean([rs.at_least_as_good(int(n), int(r)) for n, r in zip(used, ranks)]))}


def grid_table(results: dict[str, dict[str, dict]], names, grids: dict, top: int = 10) -> str:
    """Cells: median rank / worst rank / runs in the top `top` (10, or 1: runs that found the optimum)."""
    head = "| method | " + " | ".join(f"{g} ({grids[g].role}): median / worst / {'top 10' if top == 10 else 'at rank 1'}"
                                     for g in names) + " |"
    lines = [head, "|---|" + "---|" * len(names)]
    for label in [k for k in next(iter(results.values())) if not k.startswith("_")]:
        cells = []
        for g in names:
            s = results[g][label]
            short = "" if s["simulations_mean"] >= results[g]["_budget"] else f" ({s['simulations_mean']:.0f} sims)"
            cells.append(f"{s['median_rank']:g} / {s['worst_rank']} / {s['top10' if top == 10 else 'top1']}/{s['runs']}"
                         f"{short}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# -- NSGA-II: twin's front against pymoo's, by hypervolume ---------------------------------------------------
def hypervolume(points: np.ndarray, ref: np.ndarray) -> float:
    """Area dominated by points (two objectives, maximised) above ref."""
    p = points[np.all(points > ref, axis=1)]
    if not len(p):
        return 0.0
    p = p[np.argsort(-p[:, 0])]
    area, top = 0.0, ref[1]
    for x, y in p:
        if y > top:
            area += (x - ref[0]) * (y - top)
            top = y
    return area


def _objectives(metrics: list[Metrics]) -> np.ndarray:
    """(1/Span_tr, 1/Span_st) of the feasible ones (twin's NSGA-II objectives)."""
    ok = [m for m in metrics if feasible(m.status, m.stepping_ok)]
    return np.array([[1 / m.span_tr_m, 1 / m.span_st_m] for m in ok]).reshape(-1, 2)


def run_pymoo_nsga2(space, counter, population, generations, seed):
    from pymoo.algorithms.moo.nsga2 import NSGA2

    problem, grid = _pymoo_problem(space, n_obj=2)

    def batch(x):
        ms = counter(_codes(space, x))
        dead = np.array([not feasible(m.status, m.stepping_ok) for m in ms])
        f = np.array([[m.span_tr_m, m.span_st_m] if not d else [1.0, 1.0] for m, d in zip(ms, dead)], float)
        return {"F": f, "G": np.where(dead, 1.0, -1.0)[:, None]}

    _pymoo_loop(NSGA2(pop_size=population, eliminate_duplicates=True, **_pymoo_operators(grid)), problem, batch,
                generations, seed)


def nsga2_runs(cols, space, population, generations, seeds) -> dict:
    lookup = Lookup(cols, space)
    every = _objectives([lookup.metrics(i) for i in range(len(cols["index"]))])
    ref = every.min(axis=0) * 0.999
    best = hypervolume(every, ref)
    out = {}
    for label, fn in (("twin NSGA-II", lambda sp, c, p, g, s: run_twin(sp, c, p, g, s,
                                                                         objectives=("transient", "steady"))),
                      ("pymoo NSGA-II", run_pymoo_nsga2)):
        shares = []
        for seed in seeds:
            counter = Counter(lookup, population * generations)
            try:
                fn(space, counter, population, generations, seed)
            except Spent:
                pass
            shares.append(hypervolume(_objectives(list(counter.cache.values())), ref) / best)
        out[label] = {"median": float(np.median(shares)), "worst": float(np.min(shares)), "shares": shares}
    return out


# -- the continuous space: the semi-active model's nine genes as ranges ---------------------------------------
# the continuous reference's check: a compass search from the best design found (share of a range; budget)
REFINE_STEP, REFINE_MIN_STEP, REFINE_BUDGET = 0.02, 1e-4, 600


def refine(simulate, space: DesignSpace, start: Design, budget: int, step: float = REFINE_STEP) -> tuple[float, Design, int]:
    """A check of the continuous reference: a batched compass search from `start` (every gene -/+ its step,
    a share of its range; on to the best neighbour that beats the centre, else the steps halve), until the
    step is below REFINE_MIN_STEP or `budget` simulations are spent. (best f3, its design, simulations)."""
    lo = np.array([g.low for g in space.genes])
    width = np.array([g.high - g.low for g in space.genes])
    centre = space.vector(start)
    fit = simulate([start])[0].fitness("f3")
    spent, h = 1, step
    while spent < budget and h >= REFINE_MIN_STEP:
        rows = []
        for j in range(len(lo)):
            for sign in (-1, 1):
                r = centre.copy()
                r[j] = np.clip(r[j] + sign * h * width[j], lo[j], lo[j] + width[j])
                if r[j] != centre[j]:
                    rows.append(r)
        rows = rows[:budget - spent]
        scores = [m.fitness("f3") for m in simulate(space.designs(np.array(rows)))]
        spent += len(rows)
        i = int(np.argmax(scores))
        if scores[i] > fit:
            centre, fit = rows[i], float(scores[i])
        else:
            h /= 2
    return fit, space.design(centre), spent


def continuous_runs(out_dir: Path, population, generations, seeds, methods, reference_methods=None,
                    reference_seeds=range(1)) -> dict:
    """Each method's best f3 at the budget, and the reference: the best of a 10x budget of every method
    (of reference_methods, where given; twin's run to that budget, patience off) over reference_seeds, and
    of every run at the budget, then checked by a compass search from it (`refine`): the reference is the
    best of all of these."""
    twin = load_model("washer2d_semiactive")
    machine = default_machine(twin, None)
    space = DesignSpace(tuple(Gene(g.name, g.low, g.high) for g in twin.space().genes), twin.design, "semiactive-9")
    profile = SpinProfile()
    windows = Windows.for_profile(profile)

    def simulate(designs):
        return evaluate(twin, designs, machine, profile, windows)

    store = out_dir / "optbench_continuous.json"
    done = json.loads(store.read_text()) if store.exists() else {}

    def run(method, gens, seed):
        long = gens > generations and method.startswith("twin")  # a 10x run: to its budget, patience off
        key = run_key(method, None, population, gens, seed, grid=False) + (" (patience 0)" if long else "")
        if key not in done:
            t0 = time.perf_counter()
            counter = Counter(simulate, population * gens)
            try:
                if long:
                    run_twin(space, counter, population, gens, seed, patience=0,
                             **({"method": "de"} if method == "twin DE" else {}))
                else:
                    METHODS[method](space, counter, population, gens, seed)
            except Spent:
                pass
            f = [m.fitness("f3") for m in counter.cache.values()]
            done[key] = {"curve": np.maximum.accumulate(f).tolist(),
                         "best_design": counter.order[int(np.argmax(f))].as_dict()}
            atomic_write_text(store, json.dumps(done))
            print(f"    {key}: {len(f)} simulations, best f3 {max(f):.4f}, {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr)
        return done[key]

    for m in methods:  # the runs at the budget first, then each method's 10x runs
        for s in seeds:
            run(m, generations, s)
    reference = {m: [run(m, 10 * generations, s) for s in reference_seeds] for m in (reference_methods or methods)}
    everything = {f"{m} (10x, seed {s})": r for m, rs in reference.items() for s, r in zip(reference_seeds, rs)} | {
        f"{m} (seed {s})": run(m, generations, s) for m in methods for s in seeds}
    ref_by = max(everything, key=lambda k: everything[k]["curve"][-1])
    found = everything[ref_by]["curve"][-1]
    key = f"refine|{json.dumps(everything[ref_by]['best_design'], sort_keys=True)}|{REFINE_STEP}|{REFINE_BUDGET}"
    if key not in done:
        t0 = time.perf_counter()
        fit, design, n = refine(simulate, space, Design.from_dict(everything[ref_by]["best_design"]), REFINE_BUDGET)
        done[key] = {"f3": fit, "design": design.as_dict(), "simulations": n}
        atomic_write_text(store, json.dumps(done))
        print(f"    refine: {n} simulations, f3 {found:.4f} -> {fit:.4f}, {time.perf_counter() - t0:.0f} s",
              file=sys.stderr)
    refined = done[key]
    ref, ref_design = (refined["f3"], refined["design"]) if refined["f3"] > found else (
        found, everything[ref_by]["best_design"])
    table = {}
    for m in methods:
        gaps = [100 * (ref - run(m, generations, s)["curve"][-1]) / ref for s in seeds]
        table[m] = {"median_gap_pct": float(np.median(gaps)), "worst_gap_pct": float(np.max(gaps)),
                    "best_gap_pct": float(np.min(gaps)), "gaps": gaps,
                    "ten_x_f3": [r["curve"][-1] for r in reference[m]] if m in reference else None,
                    "ten_x_first_within_1pct": [next((i + 1 for i, v in enumerate(r["curve"]) if v >= 0.99 * ref),
                                                     None) for r in reference[m]] if m in reference else None}
    curves = {m: [run(m, generations, s)["curve"] for s in seeds] for m in methods}
    return {"reference_f3": ref, "reference_found_f3": found, "reference_method": ref_by,
            "refined": refined, "reference_design": ref_design, "reference_methods": list(reference),
            "reference_seeds": list(reference_seeds), "table": table, "curves": curves}


# -- the small grid the test holds the default to -------------------------------------------------------------
def small_grid():
    """(columns, space, ranking) of SMALL: every one of its 27 designs simulated (a few seconds)."""
    twin = load_model()
    machine = default_machine(twin, None)
    genes = tuple(Gene(g.name, g.low, g.high, tuple(np.linspace(g.low, g.high, SMALL["levels"])))
                  for g in twin.space().genes if g.name in SMALL["genes"])
    space = DesignSpace(genes, twin.design, "small")
    profile = SpinProfile(duration_s=SMALL["duration_s"])
    rows = list(space.grid())
    ms = evaluate(twin, space.designs(rows), machine, profile, Windows(*SMALL["windows"]))
    return ms, space


def small_result() -> dict:
    ms, space = small_grid()
    rank = Ranking(np.array([m.fitness("f3") for m in ms]))
    table = {space.design(r).as_tuple(): m for r, m in zip(space.grid(), ms)}
    ranks = []
    for seed in range(SMALL["seeds"]):
        r = optimize(None, space, GASettings(population=SMALL["population"], generations=SMALL["generations"],
                                             seed=seed), machine=Machine(), evaluator=lambda ds: [table[d.as_tuple()] for d in ds])
        ranks.append(rank.of(r.best_fitness))
    return {"median_rank": float(np.median(ranks)), "worst_rank": int(max(ranks)), "ranks": ranks,
            "feasible": rank.feasible, "designs": len(ms)}


# -- the figure ----------------------------------------------------------------------------------------------
def figure(path: Path, panels: dict[str, dict], budget: int) -> None:
    """Median rank of the best design so far against simulations, each method, each grid; the continuous
    space's panel: the median gap to the 10x reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colour = {label: f"C{i}" for i, label in enumerate(METHODS)}  # one colour per method on every panel
    n = len(panels)
    cols = min(3, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.6 * cols, 4.2 * rows), squeeze=False)
    for ax, (title, p) in zip(axes.flat, panels.items()):
        b = p.get("budget", budget)
        x = np.arange(1, b + 1)
        if "random" in p:
            ax.plot(x, [p["random"].median(int(k)) for k in x], "k:", lw=1.2, label="random search, median")
        for label, curves in p["curves"].items():
            m = min(b, min(len(c) for c in curves))
            y = np.median(np.array([c[:m] for c in curves], float), axis=0)
            if "reference" in p:
                y = np.maximum(100 * (p["reference"] - y) / p["reference"], 1e-3)
            ax.plot(np.arange(1, m + 1), y, lw=2.0 if label == "twin default" else 1.2, label=label,
                    color=colour.get(label))
        ax.set_yscale("log")
        ax.set_xlabel("simulations")
        ax.set_ylabel("gap to the 10x reference, % (median)" if "reference" in p else "rank of the best so far (median)")
        ax.set_title(title, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    import logging

    logging.getLogger("pygad.utils.validation").disabled = True  # PyGAD logs the budget's stop as an error
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", action="append", choices=list(GRIDS), help="grid(s) to run (default: all)")
    p.add_argument("--method", action="append", choices=list(METHODS),
                   help="method(s) to run on the grids (default: all)")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 per method on the grids (default 10)")
    p.add_argument("--continuous-seeds", type=int, default=2, help="seeds on the continuous space (default 2)")
    p.add_argument("--continuous-population", type=int, default=16,
                   help="the continuous space's population (default 16; its runs simulate)")
    p.add_argument("--continuous-generations", type=int, default=12)
    p.add_argument("--reference-seeds", type=int, default=1,
                   help="seeds 0..N-1 of each method's 10x run on the continuous space (default 1)")
    p.add_argument("--reference-methods", default=",".join(CONTINUOUS_METHODS),
                   help="comma list: the methods whose 10x run makes the continuous reference (default: every one)")
    p.add_argument("--population", type=int, default=16)
    p.add_argument("--generations", type=int, default=12)
    p.add_argument("--tune", action="store_true", help="instead: twin's default GA variants on the tuning grids")
    p.add_argument("--variant", action="append", choices=list(TUNING), metavar="LABEL",
                   help="with --tune: only this variant (its label as in the tuning table; repeatable)")
    p.add_argument("--no-continuous", action="store_true", help="leave out the continuous space (it simulates)")
    p.add_argument("--no-nsga2", action="store_true", help="leave out NSGA-II")
    p.add_argument("--only-continuous", action="store_true",
                   help="only the continuous space's runs (kept in --truth-dir; the full command then reads them)")
    p.add_argument("--truth-only", action="store_true", help="compute the grids' truth and stop")
    p.add_argument("--truth-dir", default=str(ROOT / "recordings"), help="folder of the grids' truth (cached)")
    p.add_argument("--out", default=str(ROOT / "recordings"), help="folder for the report")
    p.add_argument("--quick", action="store_true",
                   help="seconds, for the tests: a 2-level grid (64 designs, its truth in --out), twin's own methods "
                        "(no foreign optimiser, no NSGA-II, no continuous space), 2 seeds, population 5 x 3")
    args = p.parse_args(argv)
    if args.variant and not args.tune:
        p.error("--variant applies only with --tune")
    grids = dict(GRIDS)
    if args.quick:
        grids = {QUICK_GRID.name: QUICK_GRID}
        args.grid, args.seeds, args.population, args.generations = [QUICK_GRID.name], 2, 5, 3
        args.truth_dir, args.no_nsga2, args.no_continuous = args.out, True, True
    out, truth_dir = Path(args.out), Path(args.truth_dir)
    out.mkdir(parents=True, exist_ok=True)
    truth_dir.mkdir(parents=True, exist_ok=True)
    P, G = args.population, args.generations
    budget, seeds = P * G, range(args.seeds)
    names = args.grid or [g for g in grids if not args.tune or grids[g].role == "tuning"]
    stem = "optimizer_tuning" if args.tune else "optimizer_benchmark"
    t_all = time.perf_counter()
    report = [f"`python scripts/optimizer_benchmark.py {' '.join(argv if argv is not None else sys.argv[1:])}`: "
              f"budget {budget} simulations (population {P} x {G} generations) for every method, seeds 0-"
              f"{args.seeds - 1}; rank = place of the best design among the run's first {budget} simulations "
              f"among the grid's feasible designs.", ""]
    if args.tune:
        methods = {label: ("twin default", kw) for label, kw in TUNING.items()
                   if not args.variant or label in args.variant}
    else:
        methods = {m: (m, None) for m in (args.method or (QUICK_METHODS if args.quick else METHODS))}
    results, panels, data = {}, {}, {"settings": vars(args)}
    cont_methods = [m for m in CONTINUOUS_METHODS if not args.method or m in args.method]
    if args.only_continuous:
        cont = continuous_runs(truth_dir, args.continuous_population, args.continuous_generations,
                               range(args.continuous_seeds), cont_methods,
                               [m for m in args.reference_methods.split(",") if m in cont_methods],
                               range(args.reference_seeds))
        print(json.dumps({"reference_f3": cont["reference_f3"], "table": cont["table"]}, indent=1))
        return 0
    for name in names:
        cols, space, machine = truth(grids[name], truth_dir, progress=not args.quick)
        ranking = Ranking(fitness_column(cols, "f3"))
        total = len(cols["index"])
        print(f"{name}: {total:,} designs, {ranking.feasible:,} feasible", file=sys.stderr)
        if args.truth_only:
            continue
        rs = RandomSearch(ranking)
        curves = grid_runs(cols, space, ranking, methods, P, G, seeds, truth_dir / f"optbench_runs_{name}.json")
        results[name] = {label: summarise(c, budget, rs) for label, c in curves.items()}
        results[name]["_budget"] = budget
        rand = {"median_rank": float(rs.median(budget)), "expected_rank": rs.expected(budget)}
        data[name] = {"designs": total, "feasible": ranking.feasible, "role": grids[name].role, "random": rand,
                      "methods": {k: v for k, v in results[name].items() if k != "_budget"}}
        panels[f"{name} ({grids[name].role}): {ranking.feasible:,} feasible of {total:,}"] = {
            "curves": curves, "random": rs}
        if not args.tune and not args.no_nsga2:
            data.setdefault("nsga2", {})[name] = nsga2_runs(cols, space, P, G, seeds)
    if args.truth_only:
        return 0
    report += ["Grids:", "", grid_table(results, names, grids, top=1 if args.tune else 10), ""]
    report += ["Random search at the budget, median rank: " + ", ".join(
        f"{g} {data[g]['random']['median_rank']:g}" for g in names), ""]
    if "nsga2" in data:
        labels = list(next(iter(data["nsga2"].values())))
        report += ["NSGA-II (transient, steady): hypervolume of the feasible front of each run's simulations as a "
                   "share of the grid's own front; median / worst over seeds / seeds that found the whole front:", "",
                   "| grid | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
        report += [f"| {g} ({grids[g].role}) | " + " | ".join(
            f"{r[k]['median']:.7f} / {r[k]['worst']:.7f} / {sum(v >= 1 - 1e-12 for v in r[k]['shares'])}"
            for k in labels) + " |" for g, r in data["nsga2"].items()] + [""]
    if not args.tune and not args.quick:
        small = small_result()
        data["small"] = small
        report += [f"The test's small grid (washer2d {', '.join(SMALL['genes'])} at {SMALL['levels']} levels, "
                   f"{SMALL['duration_s']:g} s runs, {small['designs']} designs, {small['feasible']} feasible), "
                   f"twin default at {SMALL['population']} x {SMALL['generations']}, seeds 0-{SMALL['seeds'] - 1}: "
                   f"median rank {small['median_rank']:g}, worst {small['worst_rank']}", ""]
    if not args.tune and not args.no_continuous:
        cP, cG = args.continuous_population, args.continuous_generations
        cont = continuous_runs(truth_dir, cP, cG, range(args.continuous_seeds), cont_methods,
                               [m for m in args.reference_methods.split(",") if m in cont_methods],
                               range(args.reference_seeds))
        data["continuous"] = cont
        best_at_budget = max(c[-1] for cs in cont["curves"].values() for c in cs)
        rf = cont["refined"]
        report += [f"Continuous: washer2d_semiactive's nine genes as ranges, f3; reference {cont['reference_f3']:.4f}: "
                   f"the best of every run below and of {10 * cP * cG}-simulation runs (seeds "
                   f"{', '.join(map(str, cont['reference_seeds']))}; twin's with patience off) of "
                   f"{', '.join(cont['reference_methods'])}, found by {cont['reference_method']} "
                   f"({cont['reference_found_f3']:.4f}), then a compass search from it ({rf['simulations']} "
                   f"simulations: {rf['f3']:.4f}). Gap to it at {cP * cG} simulations ({cP} x {cG}), seeds 0-"
                   f"{args.continuous_seeds - 1}; the best of any run at {cP * cG}: {best_at_budget:.4f} "
                   f"(gap {100 * (cont['reference_f3'] - best_at_budget) / cont['reference_f3']:.2f} %):", "",
                   "| method | median gap (%) | worst gap (%) | best gap (%) | its own 10x runs: f3 | "
                   "10x runs: simulations to within 1 % |", "|---|---|---|---|---|---|"]
        report += [f"| {m} | {r['median_gap_pct']:.3f} | {r['worst_gap_pct']:.3f} | {r['best_gap_pct']:.3f} | "
                   f"{'' if r['ten_x_f3'] is None else ', '.join(format(v, '.4f') for v in r['ten_x_f3'])} | "
                   f"{'' if r['ten_x_f3'] is None else ', '.join('never' if v is None else str(v) for v in r['ten_x_first_within_1pct'])} |"
                   for m, r in cont["table"].items()] + [""]
        panels["semiactive-9 continuous: gap to the 10x reference"] = {"curves": cont["curves"],
                                                                       "reference": cont["reference_f3"],
                                                                       "budget": cP * cG}
    report.append(f"({time.perf_counter() - t_all:.0f} s)")
    if not args.tune:
        figure(out / f"{stem}.png", panels, budget)
    text = "\n".join(report)
    atomic_write_text(out / f"{stem}.md", text + "\n")
    write_json(out / f"{stem}.json", data)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
