"""twin sensitivity: the paper's one-at-a-time study (Appendix B, Fig. 15) and elasticities."""

from __future__ import annotations

import csv
import io
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from twin.cli import common
from twin.core.errors import InputError
from twin.core.output import atomic_write_text, write_json

if TYPE_CHECKING:
    from twin.studies import sensitivity as sens


def add_parser(sub):
    from twin.studies import sensitivity as sens

    p = sub.add_parser(
        "sensitivity", description="Change each design variable alone by +-each step (%%) around a design (default: "
                    "the paper's f3 optimum), record f1, f2, f3 and the stepping margin (the paper's Appendix B, "
                    "docs/paper.md), and compute the normalised local sensitivities (elasticities). One batched "
                    "evaluation.")
    common.add_model_args(p, design_default=f"{sens.DEFAULT_DESIGN} on a model with the paper's variables, else the "
                                            "model's own")
    common.add_profile_args(p)
    g = p.add_argument_group("study")
    g.add_argument("--steps", default=",".join(f"{s:g}" for s in sens.DEFAULT_STEPS),
                   help="step sizes in %%, each used with both signs (default %(default)s)")
    g.add_argument("--variables", default=None,
                   help="comma list of design variables to vary (default: all of the model's not at 0)")
    g.add_argument("--elasticity-step", type=float, default=sens.ELASTICITY_STEP,
                   help="relative step of the central differences (default %(default)s)")
    g = p.add_argument_group("output")
    g.add_argument("--csv", help="table like the paper's Appendix B (default recordings/sensitivity_<design>.csv)")
    g.add_argument("--png", help="figure like the paper's Fig. 15 (default recordings/sensitivity_<design>.png)")
    common.add_output_args(g, json="write the whole study, elasticities included, as JSON")
    p.set_defaults(run=run)


def write_table(path, study: sens.Study) -> None:
    cols = study.columns()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(cols)
    w.writerow(names)
    for i in range(len(cols["variable"])):
        w.writerow([cols[n][i] if isinstance(cols[n][i], str) else f"{cols[n][i]:.9g}" for n in names])
    atomic_write_text(path, buf.getvalue())


def format_table(study: sens.Study, label: str) -> str:
    from twin.studies import sensitivity as sens

    b = study.base
    lines = [f"design  {label}: " + "  ".join(f"{k}={v:.6g}" for k, v in study.design.as_dict().items()),
             f"base    f1={b.f1:.4f}  f2={b.f2:.4f}  f3={b.f3:.4f} (1/m)  stepping margin={b.stepping_margin_N:.3f} N"
             f"  ({study.simulations} simulations, one batch)"]
    variables = list(dict.fromkeys(r.variable for r in study.rows))
    steps = [r.step_pct for r in study.rows if r.variable == variables[0]]
    for o in sens.OUTPUTS:
        lines += ["", f"% change of {o}", "  " + f"{'step %':<8}" + "".join(f"{s:>8g}" for s in steps)]
        for v in variables:
            rs = [r for r in study.rows if r.variable == v]
            lines.append(f"  {v:<8}" + "".join(f"{study.change_pct(r, o):8.2f}" for r in rs))
    lines += ["", f"elasticities (d output / d variable * variable / |output|, +-{100 * study.elasticity_step:g} %)",
              "  " + f"{'':<8}" + "".join(f"{o:>18}" for o in sens.OUTPUTS)]
    for v in variables:
        lines.append(f"  {v:<8}" + "".join(f"{study.elasticities[v][o]:18.4f}" for o in sens.OUTPUTS))
    dead = [(r.variable, r.step_pct) for r in study.rows if not r.metrics.stepping_ok]
    if dead:
        lines.append("\nstepping check fails (a dead member for the GA) at: "
                     + ", ".join(f"{v} {s:+g} %" for v, s in dead))
    return "\n".join(lines)


def _default_path(suffix: str, label: str) -> Path:
    return Path("recordings") / f"sensitivity_{label}.{suffix}"


def run(args) -> int:
    from twin.studies import sensitivity as sens

    steps = sens.parse_steps(args.steps)
    if args.design is None:
        from twin.model.twin_model import load_model

        args.design = sens.default_design(load_model(args.model).variable_names)
    twin, design, machine = common.model_design_machine(args)
    names = twin.variable_names
    variables = names if args.variables is None else tuple(v.strip() for v in args.variables.split(",") if v.strip())
    if args.variables is None:  # a variable at 0 (washer3d_floor's tilt) has no change in % to take
        zero = [v for v in names if design[v] == 0]
        variables = tuple(v for v in names if v not in zero)
        if zero:
            print(f"note: {', '.join(zero)} {'is' if len(zero) == 1 else 'are'} 0 in this design (no change in % to "
                  "take): left out; give --variables and --set to study it from another value", file=sys.stderr)
    unknown = [v for v in variables if v not in names]
    if unknown or not variables:
        raise InputError(f"--variables takes some of {', '.join(names)}; got {args.variables!r}")
    label = (args.design or "model") + ("-set" if any(s.split("=")[0].strip() in names for s in args.set) else "")
    profile, windows, options = common.profile_windows_options(args)
    csv_path = args.csv or _default_path("csv", label)
    png_path = args.png or _default_path("png", label)
    if not (args.csv and args.png):  # a default path: its folder is made here, in the working directory
        try:
            Path("recordings").mkdir(exist_ok=True)
        except OSError as e:
            raise InputError(f"cannot create the default output folder 'recordings': {e.strerror}; "
                             "give --csv and --png") from None
    common.check_outputs(args, (csv_path, "--csv"), (png_path, "--png"))
    from tqdm import tqdm
    n = 1 + len(variables) * (2 * len(steps) + 2)
    with tqdm(total=n, desc="sensitivity", unit="sim", file=sys.stderr, dynamic_ncols=True, leave=False) as bar:
        study = sens.sensitivity(twin, design, machine, profile, windows, options, steps, variables,
                                 args.elasticity_step, progress=bar.update)
    write_table(csv_path, study)
    sens.plot(study, png_path, title=f"One-at-a-time sensitivity around {label}")
    if args.json:
        write_json(args.json, {"design": study.design.as_dict(), "machine": study.machine.as_dict(),
                               "base": study.base.as_dict(), "table": study.columns(),
                               "elasticities": study.elasticities, "elasticity_step": study.elasticity_step})
    print(format_table(study, label))
    print(f"\nwrote {csv_path} and {png_path}")
    return 0
