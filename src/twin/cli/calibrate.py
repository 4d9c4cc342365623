"""twin calibrate: fit group mass, unbalance and initial angle (and tau) to a Table-2 column."""

from __future__ import annotations

import shlex
import sys
from typing import TYPE_CHECKING

from twin.cli import common
from twin.core.errors import InputError
from twin.core.output import write_json

if TYPE_CHECKING:
    from twin.studies import calibrate as cal


def add_parser(sub):
    from twin.studies.calibrate import TABLE2_KEYS

    p = sub.add_parser(
        "calibrate", description="Fit group mass, unbalance mass (at the machine's fixed radius), initial unbalance "
                    "angle and optionally the ramp time constant so a design (default: the paper's "
                    "original) reproduces a column of the paper's Table 2 (docs/paper.md).")
    p.add_argument("--target", required=True,
                   help="rig (the measurement), paper-sim (the paper's simulation), or a JSON file with "
                        f"any of {', '.join(TABLE2_KEYS)} (signed mm) or a `twin estimate --json` output")
    common.add_model_args(p, design_default="paper on a model with the paper's variables, else the model's own")
    common.add_profile_args(p)
    g = p.add_argument_group("fit")
    g.add_argument("--fit-tau", action="store_true", help="also fit the ramp time constant (--tau is its start)")
    g.add_argument("--fit-design", default="", metavar="VAR,VAR",
                   help="also fit these design variables of the model within their declared bounds or levels "
                        "(e.g. a friction damper's friction), from the design's values")
    g.add_argument("--starts", type=int, default=6, help="least-squares starts picked from a scan (default 6)")
    g.add_argument("--max-nfev", type=int, default=60, help="residual evaluations per start (default 60)")
    g = p.add_argument_group("output")
    g.add_argument("--out", help="write the fitted machine as JSON (usable with --machine)")
    common.add_output_args(g, json="write the whole fit (values, residuals, starts) as JSON")
    common.add_live_arg(g)
    p.set_defaults(run=run, design_default="paper")


def command_line(args) -> str:
    """The command, rebuilt from the parsed options that matter (recorded in the machine file)."""
    parts = ["twin", "calibrate", "--target", args.target]
    for opt in ("model", "design", "machine"):
        if getattr(args, opt):
            parts += [f"--{opt}", getattr(args, opt)]
    for item in args.set:
        parts += ["--set", item]
    if args.profile != "ramp":
        parts += ["--profile", args.profile]
    for opt in ("rpm", "tau", "duration", "down_at", "dt", "integrator"):
        v = getattr(args, opt)
        if v is not None:
            parts += [f"--{opt.replace('_', '-')}", str(v)]
    if args.transient is not None:
        parts += ["--transient", ":".join(f"{v:g}" for v in args.transient)]
    if args.steady is not None:
        parts += ["--steady", ":".join(f"{v:g}" for v in args.steady)]
    if args.gravity is not None:
        parts.append("--gravity" if args.gravity else "--no-gravity")
    if args.check_step != "auto":
        parts += ["--check-step", args.check_step]
    if args.fit_tau:
        parts.append("--fit-tau")
    if args.fit_design:
        parts += ["--fit-design", args.fit_design]
    parts += ["--starts", str(args.starts)]
    if args.max_nfev != 60:
        parts += ["--max-nfev", str(args.max_nfev)]
    if args.out:
        parts += ["--out", args.out]
    return shlex.join(parts)


def result_dict(fit: cal.Calibration, command: str) -> dict:
    return {
        "command": command,
        "target": {"source": fit.target.source, "values_mm": fit.target.values},
        "design": fit.design.as_dict(),
        "fitted": fit.fitted(),
        "fit_tau": fit.fit_tau,
        "machine": fit.machine.as_dict(),
        "entries": fit.entries(),
        "cost": fit.cost,
        "metrics": fit.metrics.as_dict(),
        "poorly_determined": fit.poorly_determined(),
        "starts": [s.__dict__ for s in fit.starts],
        "rounds": fit.rounds,
        "simulations": fit.simulations,
    }


def format_table(fit: cal.Calibration) -> str:
    from twin.core.metrics import LABELS

    f = fit.fitted()
    lines = [f"target  {fit.target.source}",
             "design  " + "  ".join(f"{k}={v:.6g}" for k, v in fit.design.as_dict().items()),
             "",
             "fitted",
             f"  group mass m                {f['group_mass_kg']:10.4f} kg",
             f"  unbalance mass m_u          {f['unbalance_mass_kg']:10.4f} kg  (at fixed r = "
             f"{f['unbalance_radius_m']:.4g} m)",
             f"  unbalance moment m_u r      {f['unbalance_moment_kg_m']:10.5f} kg m  "
             f"(m_u r / m = {f['eccentricity_mm']:.4f} mm)",
             f"  initial angle beta0         {f['unbalance_angle_rad']:10.4f} rad ({f['unbalance_angle_deg']:.2f} deg)",
             f"  ramp tau                    {f['tau_s']:10.4f} s" + ("" if fit.fit_tau else "  (fixed)"),
             f"  machine mass M              {f['machine_mass_kg']:10.4f} kg  (cabinet kept)",
             *[f"  design {v:<20} {fit.design[v]:10.5g}" for v in fit.fit_design],
             "",
             f"  {'entry':<22}{'target':>9}{'twin':>9}{'error':>9}{'rel.':>8}",
             ]
    for e in fit.entries():
        lines.append(f"  {LABELS[e['key']]:<22}{e['target_mm']:9.3f}{e['twin_mm']:9.3f}"
                     f"{e['error_mm']:+9.3f}{100 * e['relative_error']:+7.1f}%")
    lines.append(f"\ncost 0.5*sum(rel^2) = {fit.cost:.6g}   ({len(fit.starts)} starts, {fit.rounds} batched rounds, "
                 f"{fit.simulations} simulations)")
    weak = fit.poorly_determined()
    if weak:
        lines.append(f"note: the target hardly constrains {', '.join(weak)} (its fitted value is arbitrary)")
    return "\n".join(lines)


def run(args) -> int:
    from twin.studies import calibrate as cal

    if args.design is None:
        from twin.core.design import PAPER_VARIABLES
        from twin.model.twin_model import load_model

        if load_model(args.model).variable_names == PAPER_VARIABLES:
            args.design = args.design_default
    target = cal.load_target(args.target)
    twin, design, machine = common.model_design_machine(args)
    profile, windows, options = common.profile_windows_options(args)
    common.check_outputs(args, (args.out, "--out"))
    if args.max_nfev < 1:
        raise InputError(f"--max-nfev must be >= 1, got {args.max_nfev}")
    if args.fit_tau and not (cal.BOUNDS["tau_s"][0] <= profile.tau_s <= cal.BOUNDS["tau_s"][1]):
        lo, hi = cal.BOUNDS["tau_s"]
        raise InputError(f"--tau {profile.tau_s} is outside the fitted range {lo:g} .. {hi:g} s")
    from tqdm import tqdm

    live = common.open_live("calibration", args, label=f"twin calibrate --target {args.target}")
    on_batch = (lambda names, points, r: live.send("batch", names, points, r, target.keys)) if live else None
    try:
        with tqdm(desc="calibrate", unit="sim", file=sys.stderr, dynamic_ncols=True, leave=False) as bar:
            fit = cal.calibrate(twin, target, design, machine, profile, windows, options, fit_tau=args.fit_tau,
                                starts=args.starts, max_nfev=args.max_nfev, progress=bar.update,
                                fit_design=[v.strip() for v in args.fit_design.split(",") if v.strip()],
                                on_batch=on_batch)
    finally:
        if live is not None:
            live.close()
    command = command_line(args)
    if args.out:
        write_json(args.out, fit.machine_json(command))
    if args.json:
        write_json(args.json, result_dict(fit, command))
    print(format_table(fit))
    return 0
