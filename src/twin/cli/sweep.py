"""twin sweep: many designs (a CSV, the paper's full grid, a TOML grid or a Latin hypercube), streamed to disk."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from twin.core import space as space_mod
from twin.cli import common
from twin.core.design import PAPER_VARIABLES
from twin.core.errors import InputError

if TYPE_CHECKING:
    from twin.studies import sweep as sweep_mod


def add_parser(sub):
    from twin.studies import sweep as sweep_mod

    p = sub.add_parser(
        "sweep", description="Evaluate many designs and write one row per design (design, varied machine parameters, "
                    "every metric of twin simulate, status). Rows stream to --out as chunks finish; running the "
                    "same command again resumes an interrupted sweep.")
    g = p.add_argument_group("designs (one source)")
    g.add_argument("--designs", metavar="CSV", help="CSV whose columns are the model's variables (k,c,xs,zs,xd,zd on "
                                                    "the shipped models) (+ optional machine columns)")
    g.add_argument("--grid", metavar="paper|model|FILE.toml",
                   help="paper: all 8^6 = 262,144 level combinations; model: every combination of the levels the "
                        "model declares; or a TOML file of levels per variable")
    g.add_argument("--lhs", type=int, metavar="N",
                   help="N Latin-hypercube samples over the paper's ranges (a model with other variables: over its "
                        "declared levels and bounds), or over --grid FILE.toml's bounds")
    g.add_argument("--seed", type=int, default=None, help="--lhs random seed (default 0)")
    g = p.add_argument_group("output")
    g.add_argument("--out", help="results file: .csv, or .parquet (streamed to OUT.partial.csv until complete); "
                                 "'-', a pipe or a device: CSV rows streamed there, not resumable")
    g.add_argument("--overwrite", action="store_true", help="start again even if --out holds an earlier sweep")
    g.add_argument("--top", type=int, metavar="N", help="print the N best feasible designs")
    g.add_argument("--fitness", default="f3", choices=sweep_mod.FITNESS, help="ranking for --top (default f3)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    common.add_output_args(g, record="write a rerun recording (.rrd): every design in design space coloured "
                                     "by --fitness, and the best feasible design's run",
                           spawn="open the recording in the rerun viewer when written")
    common.add_live_arg(g)
    common.add_model_args(p)
    common.add_profile_args(p)
    common.add_loads_args(p)
    common.add_backend_args(p)
    p.set_defaults(run=run)


def plan_from_args(args, twin, design, machine) -> sweep_mod.Plan:
    """The rows the options ask for (InputError for none, several or a bad file)."""
    from twin.studies import sweep as sweep_mod

    sources = [s for s in ("designs", "grid", "lhs") if getattr(args, s) is not None]
    if not sources:
        raise InputError("give the designs: --designs CSV, --grid paper|model|FILE.toml or --lhs N")
    if args.seed is not None and args.lhs is None:
        raise InputError("--seed only applies to --lhs")
    if args.lhs is not None:
        if args.designs is not None:
            raise InputError("--lhs samples a space; it cannot be combined with --designs")
        if args.grid in ("paper", "model"):
            raise InputError(f"--lhs samples the model's ranges itself; give --grid only with a TOML file of bounds, "
                             f"not {args.grid}")
        seed = 0 if args.seed is None else args.seed
        if args.grid is None:
            space = (space_mod.continuous(design) if design.names == PAPER_VARIABLES
                     else dataclasses.replace(twin.space(), base=design))
            return sweep_mod.lhs_plan(args.lhs, seed, space, (), machine)
        space, axes = sweep_mod.load_sweep_space(_existing(args.grid, "--grid"), design)
        return sweep_mod.lhs_plan(args.lhs, seed, space, axes, machine)
    if len(sources) > 1:
        raise InputError("give one of --designs CSV or --grid paper|FILE.toml")
    if args.designs is not None:
        return sweep_mod.read_designs_csv(_existing(args.designs, "--designs"), machine, twin)
    if args.grid == "paper":
        return sweep_mod.paper_grid(machine, design)
    if args.grid == "model":
        return sweep_mod.grid_plan(dataclasses.replace(twin.space(), base=design), (), machine,
                                   label=f"grid of {twin.name}'s declared levels")
    space, axes = sweep_mod.load_sweep_space(_existing(args.grid, "--grid"), design)
    return sweep_mod.grid_plan(space, axes, machine, label=f"grid {Path(args.grid).name}")


def _existing(path: str, what: str) -> str:
    if not Path(path).is_file():
        raise InputError(f"{what} {path!r} is not an existing file")
    return path


def format_top(columns, rows, machine_names, design_names=("k", "c", "xs", "zs", "xd", "zd")) -> str:
    head = ["rank", "index", *design_names, *machine_names, "f1", "f2", "f3", "margin_N"]
    width = [max(10, len(h)) for h in head]
    lines = ["  ".join(f"{h:>{w}}" for h, w in zip(head, width))]
    for rank, r in enumerate(rows, start=1):
        cells = [f"{rank:d}", f"{int(columns['index'][r]):d}"]
        cells += [f"{columns[c][r]:.5g}" for c in (*design_names, *machine_names)]
        cells += [f"{columns[c][r]:.4f}" for c in ("f1", "f2", "f3", "stepping_margin_N")]
        lines.append("  ".join(f"{c:>{w}}" for c, w in zip(cells, width)))
    return "\n".join(lines)


def run(args) -> int:
    from twin.studies import sweep as sweep_mod

    if args.out is None and args.top is None:
        raise InputError("nothing to do: give --out PATH and/or --top N")
    if args.top is not None and args.top < 1:
        raise InputError(f"--top needs N >= 1, got {args.top}")
    twin, design, machine = common.model_design_machine(args)
    profile, windows, options = common.profile_windows_options(args)
    options = common.options_with_chunk(options, args)
    plan = plan_from_args(args, twin, design, machine)
    loads, how = common.load_set(args, twin, machine, profile, windows)
    common.check_outputs(args, (args.out, "--out"))
    common.live_target(args)  # a bad --live fails before the work
    with common.backend_from_args(args) as backend:
        print(f"twin sweep: {len(plan):,} designs ({plan.label}) on {backend.describe()}", file=sys.stderr)
        live, on_chunk = _live(args, twin, plan, args.fitness)
        try:
            result = sweep_mod.run_sweep(twin, plan, args.out, backend=backend, profile=profile, windows=windows,
                                         options=options, progress=not args.no_progress, overwrite=args.overwrite,
                                         loads=loads, aggregate=how or "worst", on_chunk=on_chunk)
            best = _live_best(live, twin, plan, result, machine, profile, windows, options, args.fitness, loads)
        except sweep_mod.SweepInterrupted as e:
            where = (" (no --out)" if not e.out else f" are in {str(e.out)!r}; run the same command again to resume"
                     if e.resumable else f" went to {str(e.out)!r} (a stream: a sweep resumes from a regular file only)")
            print(f"twin sweep: interrupted: {e.done:,} of {e.total:,} designs{where}", file=sys.stderr)
            return 130
        finally:
            if live is not None:
                live.close()
    from twin.core.metrics import count_statuses, none_ok

    c = result.columns
    feasible = int(result.feasible().sum())
    print(f"{len(result):,} designs: {count_statuses(c['status'])}, {feasible:,} feasible "
          f"(stepping check passed); {result.evaluated:,} evaluated now, {result.resumed:,} from an earlier run"
          + (f"; results in {args.out}" if args.out else ""))
    dead = none_ok(c["status"], "design") if len(result) else None
    if dead:  # every row is in --out as it ran; nothing to call best
        print(f"twin sweep: {dead}", file=sys.stderr)
        return 3
    if args.top is not None:
        rows = sweep_mod.top(c, args.fitness, args.top)
        print(f"\nbest {len(rows)} feasible by {args.fitness}" + (f" ({how} over {len(loads)} load cases)" if loads
                                                                 else "") + ":")
        print(format_top(c, rows, plan.machine_names, plan.design_names) if len(rows) else "  (no feasible design)")
    if args.record:
        record_sweep(args.record, twin, plan, result, machine, profile, windows, options, args.fitness, args.spawn,
                     loads, best)
    return 0


def _live(args, twin, plan, fitness):
    """(live view, on_chunk for run_sweep), or (None, None) without --live: the designs that vary,
    over the plan's range, coloured by the fitness (0 where infeasible)."""
    if common.live_target(args) is None:
        return None, None
    import numpy as np

    from twin.recording.scene import eye_of

    lo, hi = (plan.designs.min(axis=0), plan.designs.max(axis=0)) if len(plan) else (None, None)
    cols = [j for j, _ in enumerate(plan.design_names) if lo is not None and hi[j] > lo[j]]
    names = [plan.design_names[j] for j in cols]
    live = common.open_live("sweep", args, genes=names, units={v.name: v.unit for v in twin.variables},
                            lower=[float(lo[j]) for j in cols], upper=[float(hi[j]) for j in cols], fitness=fitness,
                            label=f"twin sweep: {plan.label}", eye=eye_of(twin.compile()))  # tab Best design

    def on_chunk(designs, metrics) -> None:
        rows = np.array([[d[n] for n in names] for d in designs], float).reshape(len(designs), len(names))
        fit = np.array([m.fitness(fitness) for m in metrics], float)  # 0 where not feasible
        live.send("chunk", rows, fit, np.array([m.feasible for m in metrics], bool))

    return live, on_chunk


def best_run(twin, plan, result, machine, profile, options, fitness, loads=None):
    """(the best feasible design by `fitness` as {name: value}, its run or None where no design is
    feasible; with a load set, the run in its case of lowest f3)."""
    import numpy as np

    from twin.studies import sweep as sweep_mod
    from twin.core.design import Design
    from twin.sim.simulation import simulate

    c = result.columns
    names = plan.design_names
    designs = np.column_stack([c[f] for f in names])
    rows = sweep_mod.top(c, fitness, 1)
    if not len(rows):
        return dict(zip(names, designs[0])), None
    i = int(rows[0])
    best_design = dict(zip(names, designs[i]))
    row_machine = machine.replace(**{n: float(c[n][i]) for n in plan.machine_names})
    if loads is not None:
        case = loads.cases[int(np.argmin([c[f"f3@{n}"][i] for n in loads.names]))]
        row_machine, profile = case.machine_for(row_machine), case.profile_for(profile)
    return best_design, simulate(twin, Design(best_design), row_machine, profile, options)[0]


def _live_best(live, twin, plan, result, machine, profile, windows, options, fitness, loads):
    """The best run, sent to the live view's tab Best design (None without a live view)."""
    if live is None or not live.on or not len(result):
        return None
    from twin.core.metrics import compute_metrics

    best = best_run(twin, plan, result, machine, profile, options, fitness, loads)
    if best[1] is not None:
        live.best(twin, best[1], compute_metrics(best[1], windows), windows, {v.name: v.unit for v in twin.variables})
    return best


def record_sweep(path, twin, plan, result, machine, profile, windows, options, fitness, spawn, loads=None,
                 best=None) -> None:
    """The sweep as one population on the recording's generation timeline: every design in design
    space coloured by its fitness (infeasible ones grey), plus the best run (with a load set: in its
    case of lowest f3; `best`: `best_run`'s answer, when already computed)."""
    import numpy as np

    from twin.recording import record_optimization

    c = result.columns
    names = plan.design_names
    designs = np.column_stack([c[f] for f in names])
    fit = np.where(result.feasible(), c[fitness], 0.0)
    best_design, best_traj = best if best is not None else best_run(twin, plan, result, machine, profile, options,
                                                                    fitness, loads)
    best_metrics = None
    history = [{"generation": 0, "best_fitness": float(fit.max()), "mean_fitness": float(fit.mean()),
                "total_fitness": float(fit.sum()), "dead": int((fit == 0).sum()), "evaluations": len(fit),
                "best_design": best_design}]
    record_optimization(path, history, best_traj, best_metrics, twin if best_traj is not None else None, windows,
                        population=[(designs, fit)], spawn=spawn, gene_names=list(names), sweep=True,
                        units={v.name: v.unit for v in twin.variables})
    from twin.recording.files import written
    print(written(path), file=sys.stderr)
