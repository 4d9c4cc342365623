"""twin optimize's robust-design options: --loads / --aggregate and --profile-genes (twin.evaluation.loads, twin.core.profile_space).

Kept apart from cli/optimize.py so the GA's own options there stay small: this module turns the
options into the evaluator the GA calls (twin.evaluation.designs.DesignEvaluator) and into what is written after it.
"""

from __future__ import annotations

import argparse
import math

from twin.core import profile_space
from twin.cli import common
from twin.core.design import Design
from twin.core.errors import InputError


def add_args(p: argparse.ArgumentParser) -> None:
    common.add_loads_args(p)
    g = p.add_argument_group("the spin profile as a design lever")
    g.add_argument("--profile-genes", metavar="NAME[=LOW:HIGH],...",
                   help="search the spin profile beside the suspension: tau_s, plateau_rpm, plateau_s, rpm (default "
                        "bounds " + ", ".join(f"{k} {lo:g}:{hi:g}" for k, (lo, hi) in
                                              profile_space.DEFAULT_BOUNDS.items()) + "); --space fixed keeps the "
                        "suspension as given and searches these alone")


def setup(args, twin, space, machine, profile, windows, options, backend):
    """(the space with any profile genes, the evaluator or None, the load set or None, its aggregate)."""
    from twin.evaluation.designs import DesignEvaluator

    loads, how = common.load_set(args, twin, machine, profile, windows)
    if loads is not None and args.objectives:
        raise InputError("--loads ranks by one fitness (--fitness); NSGA-II objectives over a load set are not "
                         "supported")
    if args.profile_genes:
        genes = profile_space.parse_genes(args.profile_genes, profile.duration_s)
        fields = tuple(f for f in ("rpm", "tau_s") if loads is not None and loads.sets(f))
        rpms = tuple(c.rpm for c in loads.cases if c.rpm is not None) if loads is not None else ()
        profile_space.check(genes, profile, rpms, fields)
        profile_space.check_windows(windows)
        space = profile_space.extend(space, genes, profile)
    if not space.genes:
        raise InputError("--space fixed leaves nothing to search: give --profile-genes")
    if loads is None and not args.profile_genes:
        return space, None, None, None
    return space, DesignEvaluator(twin, machine, profile, windows, options, backend, loads, how or "worst"), loads, how


def resume_evaluator(args, ck, twin, backend, saved_cases=None):
    """The evaluator a checkpoint (twin.studies.optimize.Checkpoint) needs (None: the plain one), after
    checking the options match it (saved_cases: the load cases the checkpoint ran, whole: a case's
    contents may not change)."""
    from twin.evaluation.designs import DesignEvaluator
    from twin.evaluation.loads import LoadResult

    made_with = next((m for _, m in ck.cache if isinstance(m, LoadResult)), None)
    has_genes = any(profile_space.is_profile(g.name) for g in ck.space.genes)
    if args.profile_genes:
        raise InputError("--profile-genes comes from the checkpoint on --resume; leave it out")
    loads, how = (None, None)
    if made_with is not None:
        if args.loads is None:
            raise InputError("the checkpoint was made with --loads; give the same --loads (and --aggregate) to resume")
        loads, how = common.load_set(args, twin, ck.machine, ck.profile, ck.windows)
        if (loads.names, loads.weights, how) != (made_with.names, made_with.weights, made_with.how):
            raise InputError(f"--loads/--aggregate differ from the checkpoint's (cases {', '.join(made_with.names)}, "
                             f"{made_with.how})")
        if saved_cases is not None and tuple(loads.cases) != tuple(saved_cases):
            changed = next(c.name for c, d in zip(loads.cases, saved_cases) if c != d)
            raise InputError(f"--loads changes load case {changed!r} from the checkpoint's (same names and weights, "
                             "other contents); resume with the load set the run was started with")
    elif args.loads is not None:
        raise InputError("the checkpoint was made without --loads; resume it without --loads")
    if loads is None and not has_genes:
        return None
    return DesignEvaluator(twin, ck.machine, ck.profile, ck.windows, ck.options, backend, loads, how or "worst")


def recording_inputs(result) -> tuple[list[dict], list]:
    """(history, population) for twin.recording.record_optimization, over the model's variables only
    (the recording shows the suspension; the profile genes are in the JSON)."""
    import numpy as np

    md = profile_space.model_design
    history = [g.as_dict() | {"best_design": md(Design(g.best_design)).as_dict()}
               for g in result.history]
    population = [(np.array([md(d).as_tuple() for d in result.space.designs(rows)]), fit)
                  for rows, fit in result.populations]
    return history, population


def json_extra(result, loads, how) -> dict:
    """What the result JSON gains: the best profile (with profile genes) and the load set."""
    out = {}
    if any(profile_space.is_profile(n) for n in result.best_design.names):
        out["best_profile"] = profile_space.split(result.best_design, result.profile)[1].as_dict()
    if loads is not None:
        out["loads"] = loads.as_dict() | {"aggregate": how}
    return out


def summary_lines(result) -> list[str]:
    """Per case of a load-set result: status, the fitness as measured (a dead case is marked: the GA
    scores it 0), stepping margin, spin-up."""
    from twin.evaluation.loads import LoadResult

    m = result.best_metrics
    if not isinstance(m, LoadResult):
        return []
    lines = [f"  {m.how} over {len(m.names)} cases; " + (f"dead in {', '.join(m.dead_cases)}" if m.dead_cases
                                                          else "alive in every case")
             + f"; the measures above are case {result.limiting_case()}'s, the limiting one"]
    key = result.settings.fitness
    for name, c in zip(m.names, m.metrics):  # each case's measured fitness, dead or not (its GA score is then 0)
        lines.append(f"    {name:<20} {c.status:<18} {key} {getattr(c, key):9.4f}   margin "
                     f"{c.stepping_margin_N:8.2f} N   spin-up {c.spin_up_s:6.3f} s"
                     + ("" if c.feasible else "   DEAD (scores 0)")
                     if math.isfinite(c.stepping_margin_N) else f"    {name:<20} {c.status}")
    return lines
