"""twin envelope: a design's stepping margin and tub excursion over unbalance x top speed, and its safe speeds."""

from __future__ import annotations

import sys

from twin.cli import common
from twin.core.errors import InputError
from twin.core.output import write_json

ORDER = 28


def add_parser(sub):
    from twin.studies import envelope as env_mod

    p = sub.add_parser("envelope", help="the safe spin-speed envelope: margin and excursion over unbalance x rpm",
                       description="Simulate one design over a grid of unbalance mass x top speed (one batched "
                                   "evaluation) and report the stepping margin, the largest tub excursion and the "
                                   "highest safe speed per unbalance (the cabinet does not walk, the tub stays "
                                   "within the clearance).")
    g = p.add_argument_group("grid")
    g.add_argument("--masses", default=None, metavar="A:B:STEP|LIST",
                   help="unbalance masses in kg (default 0.2:2.0:0.2)")
    g.add_argument("--rpms", default=None, metavar="A:B:STEP|LIST", help="top speeds in rpm (default 400:1400:100)")
    g.add_argument("--clearance-mm", type=float, default=None,
                   help=f"largest tub excursion allowed (default: the model's {env_mod.CLEARANCE_NUMERIC}, else "
                        f"{env_mod.DEFAULT_CLEARANCE_MM:g} mm, an estimate)")
    common.add_model_args(p)
    common.add_profile_args(p)
    common.add_backend_args(p)
    g = p.add_argument_group("output")
    common.add_output_args(g, json="write unbalance_kg, max_safe_rpm and the full grid")
    g.add_argument("--png", help="write a heat map of the stepping margin with the safe-speed line")
    common.add_output_args(g, record="write a rerun recording of the envelope",
                           spawn="with --record: open it in the rerun viewer")
    common.add_live_arg(g)
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args) -> int:
    from twin.studies import envelope as env_mod

    if args.rpm is not None:
        raise InputError("--rpm: the envelope's top speeds come from --rpms")
    twin, design, machine = common.model_design_machine(args)
    profile, windows, options = common.profile_windows_options(args)
    options = common.options_with_chunk(options, args)
    masses = (env_mod.parse_grid(args.masses, "--masses", "kg") if args.masses is not None
              else env_mod.DEFAULT_MASSES_KG)
    rpms = env_mod.parse_grid(args.rpms, "--rpms", "rpm") if args.rpms is not None else env_mod.DEFAULT_RPMS
    common.check_outputs(args, (args.png, "--png"))
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(masses) * len(rpms), desc="envelope", unit="run", file=sys.stderr, dynamic_ncols=True)
    clearance = args.clearance_mm if args.clearance_mm is not None else env_mod.clearance_of(twin)[0]
    live = common.open_live("envelope", args, masses=list(masses), rpms=list(rpms), clearance_mm=clearance,
                            label=f"twin envelope: {twin.name}")
    on_chunk = None
    if live is not None:
        from twin.recording.live import LiveEnvelope

        def on_chunk(start, cells):  # the cells as data: margins, excursions, safe
            live.send("chunk", start, *LiveEnvelope.values(cells, clearance))
    with common.backend_from_args(args) as backend:
        try:
            env = env_mod.envelope(twin, design, machine, profile, masses, rpms, args.clearance_mm, windows, options,
                                   backend=backend, progress=bar.update if bar else None,
                                   on_chunk=on_chunk,
                                   require_steady=args.steady is None)  # a given --steady is measured where given
        finally:
            if bar:
                bar.close()
            if live is not None:
                live.close()
    if args.json:
        write_json(args.json, env.as_dict() | {"model": twin.where, "windows": windows.as_dict(),
                                               "integrator": options.describe(twin)})
    if args.png:
        env_mod.heatmap([(f"{twin.name}: " + " ".join(f"{k}={v:.4g}" for k, v in design.items()), env)], args.png)
    if args.record:
        from twin.recording import record_envelope

        record_envelope(args.record, env, spawn=args.spawn)
        from twin.recording.files import written
        print(written(args.record), file=sys.stderr)
    print(format_summary(env))
    from twin.core.metrics import count_statuses

    statuses = [m.status for row in env.metrics for m in row]
    broken = [s for s in statuses if s in ("diverged", "step_not_converged")]
    if broken:
        print(f"twin envelope: {len(broken):,} of {len(statuses):,} grid runs are not trustworthy "
              f"({count_statuses(statuses)}); they count as unsafe", file=sys.stderr)
        return 3
    return 0


def format_summary(env) -> str:
    from twin.studies import envelope as env_mod

    tops = ", ".join(f"{mu:g} kg: {'none' if t is None else f'{t:.0f} rpm'}"
                     + (f" (not {', '.join(f'{r:.0f}' for r in gaps)})" if gaps else "")
                     for mu, t, gaps in zip(env.masses_kg, env.max_safe_rpm, env.unsafe_below_rpm))
    return env_mod.format_table(env) + f"\n\nhighest safe speed per unbalance: {tops}"
