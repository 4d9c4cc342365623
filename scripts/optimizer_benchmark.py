"""Optimisers against exhaustive truth: every method and setting, many seeds, equal budgets, on grids
small enough to simulate every design once.

    .venv/bin/python scripts/optimizer_benchmark.py                     # all grids, seeds 0-63
    .venv/bin/python scripts/optimizer_benchmark.py --truth-only        # just the grids' truth
    .venv/bin/python scripts/optimizer_benchmark.py --grid washer2d-rig-900 --seeds 8
    .venv/bin/python scripts/optimizer_benchmark.py --tune --seeds 16 --grid washer2d-rig-900 --grid washer2d-rig-1200
    .venv/bin/python scripts/optimizer_benchmark.py --patience --generations 100 --seeds 16
    .venv/bin/python scripts/optimizer_benchmark.py --quick --out DIR   # a 2^6 grid, 2 seeds (the tests)

Each grid's truth is computed once with twin.studies.sweep.run_sweep (resumable) into
recordings/optbench_GRID.csv; every optimiser run then uses twin.studies.truth.Lookup as its evaluator,
so the whole benchmark costs no further simulation. Every run gets the same population x
generations; what it costs is the unique designs it simulated, reported beside it. A run's rank
is the place of its returned design among the grid's feasible designs (1 = the optimum; a dead
design ranks last). Random search is the floor, by its exact rank distribution
(twin.studies.truth.RandomSearch), at each run's own number of simulations. Writes
recordings/optimizer_benchmark.{md,json,png} (--tune: recordings/optimizer_tuning.{md,json};
--patience: recordings/optimizer_patience.{md,json}).

Grids: the paper's six genes at 4 levels each over the paper's ranges (4^6 = 4,096 designs) on
washer2d with the rig machine at 900 rpm (the issue's grid) and at 1200 rpm, which chose the
defaults; and with the paper-sim machine at 900 rpm, held out to check them.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from twin import load_model
from twin.studies import sweep as sweep_mod
from twin.cli.common import default_machine
from twin.core.metrics import Windows
from twin.studies.optimize import GASettings, optimize
from twin.core.output import atomic_write_text, write_json
from twin.core.profiles import SpinProfile
from twin.core.space import DesignSpace, Gene
from twin.studies.truth import Lookup, RandomSearch, Ranking, fitness_column

ROOT = Path(__file__).resolve().parent.parent


@dataclasses.dataclass(frozen=True)
class Grid:
    """A reduced design grid on one model, machine and spin speed: every variable the model declares at
    `levels` evenly spaced levels over its declared range (washer2d: the paper's ranges)."""

    name: str
    model: str
    machine: str | None  # None: the CLI default (rig on the shipped models)
    rpm: float
    levels: int = 4

    def space(self, twin) -> DesignSpace:
        genes = tuple(Gene(g.name, g.low, g.high, tuple(np.linspace(g.low, g.high, self.levels)))
                      for g in twin.space().genes)
        return DesignSpace(genes, twin.design, self.name)


GRIDS = {
    g.name: g for g in (
        Grid("washer2d-rig-900", "washer2d", None, 900.0),
        Grid("washer2d-rig-1200", "washer2d", None, 1200.0),
        Grid("washer2d-papersim-900", "washer2d", "paper-sim", 900.0),  # held out: only checks the defaults
    )
}
QUICK_GRID = Grid("washer2d-rig-900-2levels", "washer2d", None, 900.0, levels=2)  # 64 designs, for --quick


def truth(grid: Grid, out_dir: Path, progress: bool = True):
    """(columns, space, machine): every design of the grid simulated once, cached in out_dir."""
    twin = load_model(grid.model)
    machine = default_machine(twin, grid.machine)
    space = grid.space(twin)
    plan = sweep_mod.grid_plan(space, (), machine, label=grid.name)
    profile = SpinProfile(rpm=grid.rpm)
    out = out_dir / f"optbench_{grid.name}.csv"
    t0 = time.perf_counter()
    res = sweep_mod.run_sweep(twin, plan, out, profile=profile, windows=Windows(), progress=progress)
    if res.evaluated:
        print(f"{grid.name}: {res.evaluated:,} designs simulated in {time.perf_counter() - t0:.0f} s -> {out}",
              file=sys.stderr)
    return res.columns, space, machine


@dataclasses.dataclass(frozen=True)
class Config:
    """One method and setting: a label and the GASettings fields beyond population/generations/seed."""

    label: str
    settings: dict


def run_config(columns, space, machine, ranking: Ranking, config: Config, population: int, generations: int,
               seeds) -> list[dict]:
    """One run per seed on the lookup: returned design's rank, unique designs simulated, best-so-far curve."""
    runs = []
    lookup = Lookup(columns, space)
    for seed in seeds:
        lookup.asked = []
        settings = GASettings(population=population, generations=generations, seed=seed, **config.settings)
        res = optimize(None, space, settings, machine=machine, evaluator=lookup)
        runs.append({"seed": seed, "rank": ranking.of(res.best_fitness), "fitness": res.best_fitness,
                     "unique": len(lookup.asked), "populations": len(res.history), "termination": res.termination,
                     "curve": ranking.best_after(lookup.asked).tolist()})
    return runs


def summary(runs: list[dict], rs: RandomSearch) -> dict:
    ranks = np.array([r["rank"] for r in runs])
    unique = np.array([r["unique"] for r in runs])
    return {"median_rank": float(np.median(ranks)), "worst_rank": int(ranks.max()),
            "top10": int((ranks <= 10).sum()), "runs": len(runs), "unique_mean": float(unique.mean()),
            "random_expected": float(np.mean([rs.expected(n) for n in unique])),
            "random_median": float(np.median([rs.median(n) for n in unique])),
            "p_random_as_good": float(np.mean([rs.at_least_as_good(r["unique"], r["rank"]) for r in runs])),
            "ranks": ranks.tolist(), "unique": unique.tolist()}


def table(rows: list[tuple[str, dict]]) -> str:
    lines = ["| configuration | median rank | worst rank | top 10 | unique designs simulated (mean) | random search "
             "at that count: expected / median rank | P(random search at least as good) |",
             "|---|---|---|---|---|---|---|"]
    for label, s in rows:
        lines.append(f"| {label} | {s['median_rank']:g} | {s['worst_rank']} | {s['top10']}/{s['runs']} | "
                     f"{s['unique_mean']:.1f} | {s['random_expected']:.1f} / {s['random_median']:g} | "
                     f"{s['p_random_as_good']:.2f} |")
    return "\n".join(lines)


# The configurations of the docs/optimisation.md table (population x generations as each mode reads them).
TABLE = (
    Config("paper GA (--mode paper: rws, single point, no elitism, two-stage stop)", {"mode": "paper"}),
    Config("**defaults** (tournament, single point, mutation 0.2, elitism 1, best ever)", {}),
    Config("defaults, uniform crossover", {"crossover": "uniform"}),
    Config("defaults, mutation 0.1", {"mutation_probability": 0.1}),
    Config("defaults, mutation 0.3", {"mutation_probability": 0.3}),
    Config("tournament, elitism 2, single point, mutation 0.05",
           {"elitism": 2, "mutation_probability": 0.05}),
    Config("rank, elitism 1, uniform, mutation 0.05", {"selection": "rank", "crossover": "uniform",
                                                       "mutation_probability": 0.05}),
    Config("tournament, elitism 2, uniform, mutation 0.15", {"elitism": 2, "crossover": "uniform",
                                                             "mutation_probability": 0.15}),
    Config("DE defaults (--method de: best1bin, F 0.5-1 dithered, CR 0.7)", {"method": "de"}),
    Config("DE currenttobest1bin, F 0.8, CR 0.9", {"method": "de", "de_strategy": "currenttobest1bin",
                                                    "de_mutation": 0.8, "de_recombination": 0.9}),
    Config("DE best1bin, F 0.5, CR 0.3", {"method": "de", "de_mutation": 0.5, "de_recombination": 0.3}),
)


# The stop rule: the defaults with several patience values (0: to the cap).
PATIENCE = tuple(Config(f"{m} defaults, patience {p}", {"patience": p} | ({"method": "de"} if m == "DE" else {}))
                 for m in ("GA", "DE") for p in (5, 10, 20, 30, 50, 0))

# The figure's methods, run to the cap: the curve is the best design simulated so far.
CURVES = (("paper GA (to the cap, no stage-1 stop)", {"mode": "paper", "stall_tolerance": 0.0}),
          ("GA defaults", {"patience": 0}), ("DE defaults", {"method": "de", "patience": 0}))


def tuning_configs() -> list[Config]:
    """The settings grid the defaults were chosen from: GA selection, elitism, crossover, mutation; DE strategy, F, CR."""
    out = []
    for sel in ("tournament", "rank"):
        for elit in (1, 2, 4):
            for cx in ("uniform", "single_point"):
                for mp in (0.05, 0.1, 0.15, 0.2, 0.3):
                    out.append(Config(f"{sel}, elitism {elit}, {cx}, mutation {mp:g}",
                                      {"selection": sel, "elitism": elit, "crossover": cx, "mutation_probability": mp}))
    for strat in ("best1bin", "rand1bin", "currenttobest1bin", "randtobest1bin"):
        for f in ((0.5, 1.0), 0.5, 0.8):
            for cr in (0.3, 0.7, 0.9):
                out.append(Config(f"DE {strat}, F {f}, CR {cr:g}",
                                  {"method": "de", "de_strategy": strat, "de_mutation": f, "de_recombination": cr}))
    return out


def combined_table(results: dict[str, dict[str, dict]], sort: bool) -> str:
    """Each configuration on every grid: median / worst rank / runs in the top 10 / unique designs. sort:
    best first (most runs in the top 10 over all grids, then the worst median rank)."""
    grids = list(results)
    labels = list(results[grids[0]])
    key = {c: (-sum(results[g][c]["top10"] for g in grids), max(results[g][c]["median_rank"] for g in grids),
               sum(results[g][c]["worst_rank"] for g in grids)) for c in labels}
    head = "| configuration | " + " | ".join(f"{g}: median / worst / top 10 / unique" for g in grids) + " |"
    lines = [head, "|---|" + "---|" * len(grids)]
    for c in sorted(labels, key=key.get) if sort else labels:
        cells = [f"{results[g][c]['median_rank']:g} / {results[g][c]['worst_rank']} / {results[g][c]['top10']}/"
                 f"{results[g][c]['runs']} / {results[g][c]['unique_mean']:.0f}" for g in grids]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(path: Path, curves: dict[str, dict], n_max: int) -> None:
    """Median best-so-far rank against unique designs simulated, per method, random search exact."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(curves), figsize=(6.5 * len(curves), 4.6), squeeze=False)
    for ax, (grid, c) in zip(axes[0], curves.items()):
        n = np.arange(1, n_max + 1)
        ax.plot(n, [c["random"].expected(k) for k in n], "k--", lw=1.2, label="random search, expected")
        ax.plot(n, [c["random"].median(k) for k in n], "k:", lw=1.2, label="random search, median")
        for label, runs in c["runs"].items():
            m = min(n_max, min(len(r["curve"]) for r in runs))
            med = np.median(np.array([r["curve"][:m] for r in runs]), axis=0)
            ax.plot(np.arange(1, m + 1), med, lw=1.6, label=label)
        ax.set_yscale("log")
        ax.set_xlabel("unique designs simulated")
        ax.set_ylabel("rank of the best design simulated so far (median over seeds)")
        ax.set_title(f"{grid}: {c['feasible']:,} feasible of {c['total']:,}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", action="append", choices=list(GRIDS), help="grid(s) to run (default: all)")
    p.add_argument("--seeds", type=int, default=64, help="seeds 0..N-1 per configuration (default 64)")
    p.add_argument("--population", type=int, default=20)
    p.add_argument("--generations", type=int, default=15)
    p.add_argument("--curve-generations", type=int, default=50,
                   help="generations of the runs the figure's curves come from (default 50)")
    p.add_argument("--curve-seeds", type=int, default=16, help="seeds of the figure's runs (default 16)")
    p.add_argument("--tune", action="store_true",
                   help="instead of the table: the settings grid the defaults were chosen from "
                        "(recordings/optimizer_tuning.{md,json})")
    p.add_argument("--patience", action="store_true",
                   help="instead of the table: the default GA and DE for several --patience values at "
                        "--generations (recordings/optimizer_patience.{md,json})")
    p.add_argument("--truth-only", action="store_true", help="compute the grids' truth and stop")
    p.add_argument("--truth-dir", default=str(ROOT / "recordings"), help="folder of the grids' truth (cached)")
    p.add_argument("--out", default=str(ROOT / "recordings"), help="folder for the report")
    p.add_argument("--quick", action="store_true",
                   help="seconds, for the tests: a 2-level grid (64 designs, its truth in --out), 2 seeds, population "
                        "5 x 3 generations, the figure's runs alike")
    args = p.parse_args(argv)
    grids = {name: GRIDS[name] for name in args.grid or GRIDS}
    if args.quick:
        grids = {QUICK_GRID.name: QUICK_GRID}
        args.seeds, args.population, args.generations = 2, 5, 3
        args.curve_seeds, args.curve_generations, args.truth_dir = 2, 3, args.out
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = range(args.seeds)
    stem = "optimizer_tuning" if args.tune else "optimizer_patience" if args.patience else "optimizer_benchmark"
    report = [f"`python scripts/optimizer_benchmark.py {' '.join(argv if argv is not None else sys.argv[1:])}`"
              f" — population {args.population}, generations {args.generations} (each mode's meaning), seeds 0-"
              f"{args.seeds - 1}; rank = place of the returned design among the grid's feasible designs.", ""]
    data, curves, tune = {}, {}, {}
    for name, grid in grids.items():
        columns, space, machine = truth(grid, Path(args.truth_dir), progress=not args.quick)
        ranking = Ranking(fitness_column(columns, "f3"))
        total = len(columns["index"])
        print(f"{name}: {total:,} designs, {ranking.feasible:,} feasible", file=sys.stderr)
        if args.truth_only:
            continue
        rs = RandomSearch(ranking)
        t0 = time.perf_counter()

        def runs(configs, generations=args.generations, seeds=seeds):
            return {c.label: run_config(columns, space, machine, ranking, c, args.population, generations, seeds)
                    for c in configs}

        if args.tune or args.patience:
            configs = tuning_configs() if args.tune else PATIENCE
            tune[name] = {label: summary(r, rs) for label, r in runs(configs).items()}
            data[name] = tune[name]
        else:
            report += [f"### {name}: {total:,} designs, {ranking.feasible:,} feasible, f3 "
                       f"{ranking.live[-1]:.4g}–{ranking.live[0]:.4g}", ""]
            rows = [(label, summary(r, rs)) for label, r in runs(TABLE).items()]
            report += [table(rows), ""]
            # The figure: best so far against simulations, each method run to the cap (no early stop).
            curve_runs = runs([Config(label, kw) for label, kw in CURVES], args.curve_generations,
                              range(args.curve_seeds))
            curves[name] = {"random": rs, "runs": curve_runs, "feasible": ranking.feasible, "total": total}
            data[name] = {"table": dict(rows), "feasible": ranking.feasible, "designs": total}
        print(f"{name}: benchmark in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if args.truth_only:
        return 0
    if args.patience:
        report += [combined_table(tune, sort=False), ""]
    elif tune:
        report += [f"Settings grid ({len(next(iter(tune.values())))} configurations), best first: most runs in the "
                   f"top 10, then the worst median rank:", "", combined_table(tune, sort=True), ""]
    else:
        report += ["All grids:", "", combined_table({g: d["table"] for g, d in data.items()}, sort=False), ""]
        n_max = max(len(r["curve"]) for c in curves.values() for runs in c["runs"].values() for r in runs)
        figure(out / f"{stem}.png", curves, n_max)
    text = "\n".join(report)
    atomic_write_text(out / f"{stem}.md", text + "\n")
    write_json(out / f"{stem}.json", {"settings": vars(args), "grids": data})
    print(text)
    print(f"\n(written to {out / stem}.md, .json{'' if tune else ' and .png'})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
