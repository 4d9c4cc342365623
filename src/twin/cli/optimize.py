"""twin optimize: the paper's GA (or NSGA-II) over a design space, checkpointed, with the best design exported."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from twin import space as space_mod
from twin.cli import common
from twin.errors import InputError
from twin.output import atomic_write_text, check_writable, write_csv, write_json

if TYPE_CHECKING:
    from twin.optimize import GASettings


def add_parser(sub):
    from twin import backend as backend_mod
    from twin.optimize import CROSSOVERS, FITNESS, MUTATIONS, OBJECTIVES, SELECTIONS

    p = sub.add_parser("optimize", description="Genetic-algorithm design optimisation (PAPER.md section 3).")
    g = p.add_argument_group("GA")
    g.add_argument("--fitness", default="f3", help=f"criterion: {', '.join(FITNESS)} (default f3)")
    g.add_argument("--objectives", default=None,
                   help=f"comma list of two or more of {', '.join(OBJECTIVES)}: NSGA-II Pareto run instead")
    g.add_argument("--space", default="model",
                   help="model (the variables the MJCF declares; the paper's 8 levels per gene unless it says "
                        "otherwise), paper, continuous, or a TOML file")
    g.add_argument("--population", type=int, default=50)
    g.add_argument("--generations", type=int, default=100, help="generation cap (default 100, the paper's)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--selection", default="rws", help=f"{', '.join(SELECTIONS)} (default rws, the paper's)")
    g.add_argument("--crossover", default="single_point", help=", ".join(CROSSOVERS))
    g.add_argument("--crossover-probability", type=float, default=0.85)
    g.add_argument("--mutation", default="random", help=", ".join(MUTATIONS))
    g.add_argument("--mutation-probability", type=float, default=0.05, help="per gene (default 0.05)")
    g.add_argument("--elitism", type=int, default=0, help="best members copied unchanged (default 0)")
    g.add_argument("--stall-tolerance", type=float, default=0.01,
                   help="a: relative change of total fitness counted as no change (default 0.01)")
    g.add_argument("--stall-generations", type=int, default=5, help="generations in a row (default 5)")
    common.add_model_args(p)
    common.add_profile_args(p)
    backend_mod.add_backend_args(p)
    g = p.add_argument_group("output")
    g.add_argument("--json", help="write best design, metrics, history, termination and settings")
    g.add_argument("--export", help="write the best design as MJCF (twin simulate --model reproduces it)")
    g.add_argument("--pareto", help="NSGA-II: write the Pareto front as CSV (JSON goes into --json)")
    g.add_argument("--record", help="write a rerun recording (.rrd): fitness history, genes, population, "
                                    "the best design's run")
    g.add_argument("--spawn", action="store_true", help="open the recording in the rerun viewer when written")
    g.add_argument("--checkpoint", help="write a checkpoint after every generation")
    g.add_argument("--resume", help="continue from a checkpoint (its settings are used)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def _settings(args) -> GASettings:
    from twin.optimize import GASettings

    objectives = tuple(o.strip() for o in args.objectives.split(",")) if args.objectives else ()
    return GASettings(fitness=args.fitness, population=args.population, generations=args.generations,
                      seed=args.seed, selection=args.selection, crossover=args.crossover,
                      crossover_probability=args.crossover_probability, mutation=args.mutation,
                      mutation_probability=args.mutation_probability, elitism=args.elitism,
                      stall_tolerance=args.stall_tolerance, stall_generations=args.stall_generations,
                      objectives=objectives)


def _progress_bar(total: int, label: str, quiet: bool):
    if quiet:
        return None, lambda g: None
    from tqdm import tqdm

    bar = tqdm(total=total + 1, desc=label, unit="gen", file=sys.stderr, dynamic_ncols=True)

    def update(g):
        bar.n = g.generation + 1
        bar.set_postfix(best=f"{g.best_fitness:.4g}", dead=g.dead, evals=g.evaluations, refresh=False)
        bar.refresh()

    return bar, update


def _record(args, result, twin) -> None:
    """The run as a rerun recording: history, genes, population per generation, the best run."""
    import numpy as np

    from twin.optimize import OBJECTIVES
    from twin.recording import record_optimization
    from twin.simulation import simulate

    best = simulate(twin, result.best_design, result.machine, result.profile, result.options)[0]
    population = [(np.array([d.as_tuple() for d in result.space.designs(rows)]), fit)
                  for rows, fit in result.populations]
    objectives = result.settings.objectives
    two = result.fronts is not None and len(objectives) == 2
    record_optimization(args.record, [g.as_dict() for g in result.history], best, result.best_metrics, twin,
                        result.windows, population=population, pareto=result.fronts if two else None,
                        spawn=args.spawn, **({"objective_names": [OBJECTIVES[o][0] for o in objectives]}
                                             if two else {}))
    print(f"recording written to {args.record} (open it with: rerun {args.record})", file=sys.stderr)


def _write(args, result, twin) -> None:
    if args.json:
        write_json(args.json, result.as_dict() | {"model": twin.where})
    if args.export:
        atomic_write_text(args.export, twin.export_xml(result.best_design, result.machine))
    if args.pareto and result.pareto is not None:
        rows = result.pareto
        cols = {k: [r["design"][k] for r in rows] for k in result.space.base.names}
        cols |= {f"obj_{k}": [r["objectives"][k] for r in rows] for k in result.settings.objectives}
        cols |= {k: [r[k] for r in rows] for k in ("span_tr_m", "span_st_m", "radial_max_mm", "stepping_margin_N")}
        write_csv(args.pareto, cols)
    if args.record:
        _record(args, result, twin)


def _summary(result) -> str:
    m, d = result.best_metrics, result.best_design
    t = result.termination
    label = ",".join(result.settings.objectives) if result.settings.multi_objective else result.settings.fitness
    lines = [f"best design ({label}): " + "  ".join(f"{k}={v:.6g}" for k, v in d.as_dict().items()),
             f"  fitness {result.best_fitness:.6g}   f1 {m.f1:.4g}  f2 {m.f2:.4g}  f3 {m.f3:.4g}",
             f"  x transient {m.x_tr_max_mm:.3f} / {m.x_tr_min_mm:.3f} mm   z transient {m.z_tr_max_mm:.3f} / "
             f"{m.z_tr_min_mm:.3f} mm",
             f"  steady amplitude x {m.x_ss_amp_mm:.3f} mm  z {m.z_ss_amp_mm:.3f} mm   stepping margin "
             f"{m.stepping_margin_N:.2f} N ({'pass' if m.stepping_ok else 'FAIL'})",
             f"termination: stage {t['stage']} at generation {t['generation']} ({t['reason']}); "
             f"{result.evaluations} designs simulated"]
    if result.pareto is not None:
        lines.append(f"Pareto front: {len(result.pareto)} non-dominated feasible designs")
    return "\n".join(lines)


def run(args) -> int:
    from twin import backend as backend_mod

    twin, design, machine = common.model_design_machine(args)
    profile, windows, options = common.profile_windows_options(args)
    for path, what in ((args.json, "--json"), (args.export, "--export"), (args.pareto, "--pareto"),
                       (args.checkpoint, "--checkpoint")):
        check_writable(path, what)
    if args.spawn and not args.record:
        raise InputError("--spawn needs --record")
    if args.record:
        from twin.recording import check_path

        check_path(args.record, "--record")
    if args.pareto and not args.objectives and not args.resume:
        raise InputError("--pareto needs --objectives (a multi-objective run)")
    if args.resume:
        from twin.optimize import _load_checkpoint

        state = _load_checkpoint(args.resume)["state"]
        if args.pareto and not state["settings"].multi_objective:
            raise InputError("--pareto needs a multi-objective run; the checkpoint is a single-objective one")
        total = state["settings"].generations
    else:
        total = None
    settings = None if args.resume else _settings(args)
    if args.resume:
        space = None
    elif args.space == "model":
        import dataclasses

        space = dataclasses.replace(twin.space(), base=design)
    else:
        space = space_mod.resolve(args.space, base=design)
    total = settings.generations if settings else total
    label = "GA " + (",".join(settings.objectives) if settings and settings.objectives else
                     settings.fitness if settings else "resume")
    options = backend_mod.options_with_chunk(options, args)
    with backend_mod.backend_from_args(args) as backend:
        return _run(args, twin, space, settings, machine, profile, windows, options, backend, total, label)


def _run(args, twin, space, settings, machine, profile, windows, options, backend, total, label) -> int:
    from twin.optimize import Interrupted, optimize

    bar, update = _progress_bar(total, label, args.quiet)
    try:
        result = optimize(twin, space, settings, machine, profile, windows, options,
                          checkpoint=args.checkpoint, resume=args.resume, progress=update, backend=backend)
    except Interrupted as stop:
        if bar:
            bar.close()
        if stop.result is None:
            print("twin optimize: interrupted before the first generation finished; nothing to write",
                  file=sys.stderr)
            return 130
        _write(args, stop.result, stop.result.twin or twin)
        print(_summary(stop.result))
        print("twin optimize: interrupted; wrote what was found so far" +
              (f" (resume with --resume {args.checkpoint})" if args.checkpoint else ""), file=sys.stderr)
        return 130
    if bar:
        bar.close()
    _write(args, result, result.twin or twin)
    print(_summary(result))
    return 0

