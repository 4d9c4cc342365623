"""twin optimize: a GA (measured defaults, or the paper's), NSGA-II or DE over a design space, checkpointed, with
the best design exported."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import numpy as np

from twin.core import profile_space
from twin.core import space as space_mod
from twin.cli import _robust, common
from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.output import atomic_write_text, names_stdout, write_csv, write_json

if TYPE_CHECKING:
    from twin.studies.optimize import GASettings


def add_parser(sub):
    from twin.studies.optimize import (CROSSOVERS, DE_STRATEGIES, DEFAULT_DE, DEFAULT_GA, DEFAULT_SEARCH, DEFAULT_STOP,
                                       FITNESS, METHODS, MODES, MUTATIONS, OBJECTIVES, PAPER_GA, PAPER_STOP, SELECTIONS)

    p = sub.add_parser("optimize", help="optimise the suspension: a tuned GA (default), the paper's GA, NSGA-II or "
                                        "differential evolution",
                       description="Design optimisation over a design space. The default GA's settings were chosen "
                                   "against exhaustive truth (scripts/optimizer_benchmark.py); --mode paper is the "
                                   "paper's GA (docs/paper.md), bit for bit.")
    g = p.add_argument_group("optimiser")
    g.add_argument("--method", default="ga", choices=METHODS,
                   help="ga: PyGAD's genetic algorithm (default); de: scipy's differential evolution")
    g.add_argument("--mode", default="default", choices=MODES,
                   help="default: the measured defaults, best design ever evaluated, stop on --patience; paper: "
                        "the paper's GA (rws, single point, no elitism, two-stage termination), bit for bit as twin "
                        "ran it before its defaults were measured (docs/optimisation.md)")
    g.add_argument("--fitness", default="f3", help=f"criterion: {', '.join(FITNESS)} (default f3)")
    g.add_argument("--objectives", default=None,
                   help=f"comma list of two or more of {', '.join(OBJECTIVES)}: NSGA-II Pareto run instead")
    g.add_argument("--space", default="model",
                   help="model (the variables the MJCF declares; the paper's 8 levels per gene unless it says "
                        "otherwise), paper, continuous, a TOML file, or fixed (the design as given; with "
                        "--profile-genes)")
    g.add_argument("--population", type=int, default=50)
    g.add_argument("--generations", type=int, default=100,
                   help="default mode: the number of populations evaluated, the initial one included, at most "
                        "(population x generations designs requested); paper mode: the cap of the second stage, "
                        "so N+1 populations are evaluated including the initial one (default 100)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--patience", type=int, default=None,
                   help=f"default mode: stop when the best design has not improved for N generations; 0 runs to "
                        f"the cap (default {DEFAULT_STOP['patience']})")
    g.add_argument("--stall-tolerance", type=float, default=None,
                   help=f"paper mode: a, relative change of total fitness counted as no change "
                        f"(default {PAPER_STOP['stall_tolerance']:g})")
    g.add_argument("--stall-generations", type=int, default=None,
                   help=f"paper mode: generations in a row (default {PAPER_STOP['stall_generations']})")
    g.add_argument("--fresh", choices=("yes", "no"), default=None,
                   help="default mode (GA, NSGA-II): every generation simulates --population designs not simulated "
                        "before, a budget of population x generations simulations (default yes)")
    g.add_argument("--polish-pairs", choices=("yes", "no"), default=None,
                   help="default mode, a grid: once no one-gene move beats the best, try the two-gene moves "
                        "before the polish ends (default yes)")
    g.add_argument("--polish-restarts", choices=("yes", "no"), default=None,
                   help="default mode, one fitness: once the best is polished to its end, later polishes climb "
                        "from the best design no polish has looked at (default yes)")
    g.add_argument("--polish-after", type=int, default=None, metavar="N",
                   help="default mode, one fitness: polish the best design by a coordinate search once it has not "
                        f"improved for N generations, inside the budget; 0: never (default "
                        f"{DEFAULT_SEARCH['polish_after']})")
    g = p.add_argument_group("GA (--method ga); defaults: --mode default / --mode paper")
    ga_defaults = {k: f"{DEFAULT_GA[k]:g} / {PAPER_GA[k]:g}" if not isinstance(DEFAULT_GA[k], str) else
                   f"{DEFAULT_GA[k]} / {PAPER_GA[k]}" for k in DEFAULT_GA}
    g.add_argument("--selection", default=None, help=f"{', '.join(SELECTIONS)} ({ga_defaults['selection']})")
    g.add_argument("--crossover", default=None, help=f"{', '.join(CROSSOVERS)} ({ga_defaults['crossover']})")
    g.add_argument("--crossover-probability", type=float, default=None,
                   help=f"({ga_defaults['crossover_probability']})")
    g.add_argument("--mutation", default=None, help=f"{', '.join(MUTATIONS)} ({ga_defaults['mutation']})")
    g.add_argument("--mutation-probability", type=float, default=None,
                   help=f"per gene ({ga_defaults['mutation_probability']})")
    g.add_argument("--elitism", type=int, default=None,
                   help="best members copied unchanged (half the population, at least 1 / "
                        f"{PAPER_GA['elitism']})")
    g = p.add_argument_group("differential evolution (--method de)")
    g.add_argument("--de-strategy", default=None, help=f"{', '.join(DE_STRATEGIES)} "
                                                        f"(default {DEFAULT_DE['de_strategy']})")
    g.add_argument("--de-mutation", default=None, metavar="F|LOW:HIGH",
                   help="differential weight F, or LOW:HIGH dithered per generation (default "
                        f"{':'.join(f'{v:g}' for v in DEFAULT_DE['de_mutation'])})")
    g.add_argument("--de-recombination", type=float, default=None,
                   help=f"crossover probability CR (default {DEFAULT_DE['de_recombination']:g})")
    common.add_model_args(p)
    common.add_profile_args(p)
    _robust.add_args(p)
    common.add_backend_args(p)
    g = p.add_argument_group("output")
    common.add_output_args(g, json="write best design, metrics, history, termination and settings")
    g.add_argument("--export", help="write the best design as MJCF (twin simulate --model reproduces it)")
    g.add_argument("--pareto", help="NSGA-II: write the Pareto front as CSV (JSON goes into --json)")
    common.add_output_args(g, record="write a rerun recording (.rrd): fitness history, genes, population, "
                                     "the best design's run",
                           spawn="open the recording in the rerun viewer when written")
    common.add_live_arg(g)
    g.add_argument("--checkpoint", help="write a checkpoint after every generation")
    g.add_argument("--resume", help="continue from a checkpoint (its settings are used)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def _de_mutation(text: str | None):
    if text is None:
        return None
    try:
        parts = [float(v) for v in text.split(":")]
    except ValueError:
        raise InputError(f"--de-mutation must be F or LOW:HIGH, got {text!r}") from None
    if len(parts) > 2:
        raise InputError(f"--de-mutation must be F or LOW:HIGH, got {text!r}")
    return tuple(parts) if len(parts) == 2 else parts[0]


def _settings(args) -> GASettings:
    from twin.studies.optimize import GASettings

    objectives = tuple(o.strip() for o in args.objectives.split(",")) if args.objectives else ()
    return GASettings(fitness=args.fitness, population=args.population, generations=args.generations,
                      seed=args.seed, method=args.method, mode=args.mode, selection=args.selection,
                      crossover=args.crossover, crossover_probability=args.crossover_probability,
                      mutation=args.mutation, mutation_probability=args.mutation_probability, elitism=args.elitism,
                      patience=args.patience, stall_tolerance=args.stall_tolerance,
                      stall_generations=args.stall_generations, de_strategy=args.de_strategy,
                      de_mutation=_de_mutation(args.de_mutation), de_recombination=args.de_recombination,
                      objectives=objectives, fresh=None if args.fresh is None else args.fresh == "yes",
                      polish_after=args.polish_after,
                      polish_pairs=None if args.polish_pairs is None else args.polish_pairs == "yes",
                      polish_restarts=None if args.polish_restarts is None else args.polish_restarts == "yes")


def _progress_bar(total: int, label: str, quiet: bool):
    """A bar over the populations a run may evaluate (total), one step per generation."""
    if quiet:
        return None, lambda g: None
    from tqdm import tqdm

    bar = tqdm(total=total, desc=label, unit="gen", file=sys.stderr, dynamic_ncols=True)

    def update(g):
        bar.n = g.generation + 1
        bar.set_postfix(best=f"{g.best_fitness:.4g}", dead=g.dead, evals=g.evaluations, refresh=False)
        bar.refresh()

    return bar, update


def _best_traj(args, result, twin):
    """The best design's run (with a load set: in its limiting case), for the recording and the live view."""
    from twin.sim.simulation import simulate

    return simulate(twin, *result.best_run(args.load_set), result.options)[0]


def _record(args, result, twin, best=None) -> None:
    """The run as a rerun recording: history, genes, population per generation, the best run."""
    from twin.studies.optimize import OBJECTIVES
    from twin.recording import record_optimization

    best = best if best is not None else _best_traj(args, result, twin)
    history, population = _robust.recording_inputs(result)
    objectives = result.settings.objectives
    two = result.fronts is not None and len(objectives) == 2
    record_optimization(args.record, history, best, result.best_run_metrics(), twin,
                        result.windows, population=population, pareto=result.fronts if two else None,
                        spawn=args.spawn, units={v.name: v.unit for v in twin.variables},
                        **({"objective_names": [OBJECTIVES[o][0] for o in objectives]} if two else {}))
    from twin.recording.files import written
    print(written(args.record), file=sys.stderr)


def _write(args, result, twin, live=None) -> None:
    best = None
    if live is not None and live.on:  # the live view's tab Best design, before the files are written
        best = _best_traj(args, result, twin)
        live.best(twin, best, result.best_run_metrics(), result.windows, {v.name: v.unit for v in twin.variables})
    if args.json:
        write_json(args.json, result.as_dict() | {"model": twin.where}
                   | _robust.json_extra(result, args.load_set, args.aggregate_used))
    if args.export:
        o = result.options  # the run's own gravity, step and integrator: the export runs what ran
        atomic_write_text(args.export, twin.export_xml(result.best_run()[0], result.machine, gravity=o.gravity,
                                                       timestep_s=o.timestep_s, integrator=o.integrator))
    if args.pareto and result.pareto is not None:
        rows = result.pareto
        cols = {k: [r["design"][k] for r in rows] for k in result.space.base.names}
        cols |= {f"obj_{k}": [r["objectives"][k] for r in rows] for k in result.settings.objectives}
        cols |= {k: [r[k] for r in rows] for k in ("span_tr_m", "span_st_m", "radial_max_mm", "stepping_margin_N")}
        write_csv(args.pareto, cols)
    if args.record:
        _record(args, result, twin, best)


def _termination(t: dict) -> str:
    if "stage" in t:  # paper mode
        return f"stage {t['stage']} at generation {t['generation']} ({t['reason']})"
    return f"{t['rule']} ({t['reason']}) at generation {t['generation']}, {t['populations_evaluated']} populations"


def _summary(result) -> str:
    m, d = result.best_run_metrics(), result.best_design
    t = result.termination
    label = ",".join(result.settings.objectives) if result.settings.multi_objective else result.settings.fitness
    lines = [f"best design ({label}): " + "  ".join(f"{k}={v:.6g}" for k, v in d.as_dict().items()),
             f"  fitness {result.best_fitness:.6g}   f1 {m.f1:.4g}  f2 {m.f2:.4g}  f3 {m.f3:.4g}",
             f"  x transient {m.x_tr_max_mm:.3f} / {m.x_tr_min_mm:.3f} mm   z transient {m.z_tr_max_mm:.3f} / "
             f"{m.z_tr_min_mm:.3f} mm",
             f"  steady amplitude x {m.x_ss_amp_mm:.3f} mm  z {m.z_ss_amp_mm:.3f} mm   stepping margin "
             f"{m.stepping_margin_N:.2f} N ({'pass' if m.stepping_ok else 'FAIL'})",
             *_robust.summary_lines(result),
             f"termination: {_termination(t)}; {result.evaluations} designs simulated"
             + (f" of a budget of {result.budget}" if result.budget else "")
             + f" (the best first at {result.best_evaluation})"]
    polished = [p for p in result.polish or () if p["to_fitness"] > p["best_before"]]
    if result.polish:
        lines.append(f"polish: {len(result.polish)} time(s), {sum(p['simulated'] for p in result.polish)} designs; "
                     + (f"it raised the best from {polished[0]['best_before']:.6g} to {polished[-1]['to_fitness']:.6g}"
                        if polished else "no neighbour beat the best"))
    if result.pareto is not None:
        lines.append(f"Pareto front: {len(result.pareto)} non-dominated feasible designs")
    return "\n".join(lines)


# What a resumed run may still be told: where its results go and where it runs. Everything else
# (model, design, machine, profile, windows, integration, GA settings) is the checkpoint's.
RESUME_OPTIONS = {"json", "export", "pareto", "record", "spawn", "live", "checkpoint", "resume", "quiet", "backend",
                  "scheduler", "workers", "chunk", "threads", "loads", "aggregate", "run", "command"}


def _check_resume(args) -> None:
    """--resume continues the checkpoint's run: an option that would change it is refused, not ignored."""
    from twin.cli import build_parser

    defaults = vars(build_parser().parse_args(["optimize"]))
    given = [k for k, v in vars(args).items()
             if k not in RESUME_OPTIONS and not k.startswith("_") and k in defaults and v != defaults[k]]
    if given:
        flags = ", ".join("--" + k.replace("_", "-") for k in given)
        raise InputError(f"--resume continues the checkpoint's run with its own model, design, machine, profile and "
                         f"settings; {flags} would be ignored: leave {'it' if len(given) == 1 else 'them'} out")


def run(args) -> int:

    if args.resume:
        _check_resume(args)
    twin, design, machine = common.model_design_machine(args)
    profile, windows, options = common.profile_windows_options(args)
    if args.checkpoint is not None and names_stdout(args.checkpoint):
        raise InputError("--checkpoint is read back by --resume: give a file, not standard output")
    common.check_outputs(args, (args.export, "--export"), (args.pareto, "--pareto"), (args.checkpoint, "--checkpoint"))
    if args.pareto and not args.objectives and not args.resume:
        raise InputError("--pareto needs --objectives (a multi-objective run)")
    common.live_target(args)
    ck = None
    if args.resume:
        from twin.studies.optimize import load_checkpoint

        ck = load_checkpoint(args.resume)
        if args.pareto and not ck.settings.multi_objective:
            raise InputError("--pareto needs a multi-objective run; the checkpoint is a single-objective one")
        total = ck.settings.last_generation + 1
    else:
        total = None
    settings = None if args.resume else _settings(args)
    if args.resume:
        space = None
    elif args.space == "model":
        import dataclasses

        space = dataclasses.replace(twin.space(), base=design)
    elif args.space == "fixed":
        space = space_mod.DesignSpace((), design, "fixed")
    else:
        space = space_mod.resolve(args.space, base=design)
    total = settings.last_generation + 1 if settings else total
    label = ((settings.method.upper() + " " + (",".join(settings.objectives) if settings.objectives else
                                                 settings.fitness)) if settings else "resume")
    options = common.options_with_chunk(options, args)
    if not args.resume:
        _check_export(args, twin, design, machine, options)
    with common.backend_from_args(args) as backend:
        if ck is not None:
            twin_ck = ck.twin()
            _check_export(args, twin_ck, twin_ck.design, twin_ck.machine, options)
            evaluator = _robust.resume_evaluator(args, ck, twin_ck, backend, ck.loads)
            args.load_set, args.aggregate_used = evaluator and evaluator.loads, evaluator and evaluator.how
        else:
            space, evaluator, args.load_set, args.aggregate_used = _robust.setup(
                args, twin, space, machine, profile, windows, options, backend)
        live = _live(args, space if space is not None else ck.space, twin, label)
        try:
            return _run(args, twin, space, settings, machine, profile, windows, options, backend, total, label,
                        evaluator, live)
        finally:
            if live is not None:
                live.close()


def _check_export(args, twin, design, machine, options) -> None:
    """With --export, an export that cannot be written is known before the optimisation, not after it:
    the base design's is made and dropped (the best design's differs from it only in its values)."""
    if args.export:
        twin.export_xml(design, machine, gravity=options.gravity, timestep_s=options.timestep_s,
                        integrator=options.integrator)


def _live(args, space, twin, label):
    """The live view of the run (None without --live): the model's genes over the space's bounds."""
    if common.live_target(args) is None:
        return None
    from twin.recording.scene import eye_of

    genes = [g for g in space.genes if not profile_space.is_profile(g.name)]
    live = common.open_live("optimisation", args, genes=[g.name for g in genes],
                            units={v.name: v.unit for v in twin.variables}, lower=[g.low for g in genes],
                            upper=[g.high for g in genes], label=f"twin optimize: {label}",
                            eye=eye_of(twin.compile()))  # frames the tab Best design's 3D view
    if live is not None:
        live.genes = [g.name for g in genes]
    return live


def _population_hook(live):
    """on_population for the optimiser: each generation's model designs and fitness, to the live view."""
    if live is None:
        return None
    md = profile_space.model_design

    def send(g, designs, fitness) -> None:
        names = live.genes
        rows = np.array([[md(d)[n] for n in names] for d in designs], float).reshape(len(designs), len(names))
        live.send("generation", g.as_dict() | {"best_design": {n: md(Design(g.best_design))[n] for n in names}},
                  rows, np.asarray(fitness, float))

    return send


def _run(args, twin, space, settings, machine, profile, windows, options, backend, total, label,
         evaluator=None, live=None) -> int:
    from twin.studies.optimize import Interrupted, optimize

    bar, update = _progress_bar(total, label, args.quiet)
    try:
        result = optimize(twin, space, settings, machine, profile, windows, options, checkpoint=args.checkpoint,
                          resume=args.resume, progress=update, evaluator=evaluator or backend,
                          on_population=_population_hook(live))
    except Interrupted as stop:
        if bar:
            bar.close()
        if stop.result is None:
            print("twin optimize: interrupted before the first generation finished; nothing to write",
                  file=sys.stderr)
            return 130
        dead = _all_dead(stop.result)
        if dead:
            print(f"twin optimize: interrupted; {dead}", file=sys.stderr)
            return 130
        _write(args, stop.result, stop.result.twin or twin, live)
        print(_summary(stop.result))
        print("twin optimize: interrupted; wrote what was found so far" +
              (f" (resume with --resume {args.checkpoint})" if args.checkpoint else ""), file=sys.stderr)
        return 130
    if bar:
        bar.close()
    dead = _all_dead(result)
    if dead:  # nothing to call best: no design, no export
        print(f"twin optimize: {dead}", file=sys.stderr)
        return 3
    _write(args, result, result.twin or twin, live)
    print(_summary(result))
    return 0


def _all_dead(result) -> str | None:
    from twin.core.metrics import none_ok

    counts = result.statuses or {}
    return none_ok([s for s, n in counts.items() for _ in range(n)], "design")

