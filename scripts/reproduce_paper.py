"""Reproduce the paper's optimisation (docs/paper.md) headless and compare with its Table 5.

    python scripts/reproduce_paper.py [--population 50] [--generations 100] [--seed 0] [--machine rig]
                                      [--mode paper,default] [--out recordings]

Runs the GA for f1, f2 and f3 on the paper's 8-level genotype, in each --mode (paper: the paper's
GA, bit for bit as recorded at commit 1f8e151; default: twin optimize's measured defaults), evaluates the original design
and the paper's own Table 5 designs in the twin, and writes recordings/reproduce_paper.{md,json}:
transient max/min, steady amplitudes, f1-f3 and the stepping margin of each, with the GA's
termination, generations and number of designs simulated; and each GA run as
recordings/ga_f1.json ... (paper mode) and recordings/ga_default_f1.json ... (the `twin optimize
--json` schema, for scripts/paper_grid.py --ga).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from twin import load_model
from twin.core import space as space_mod
from twin.cli.common import default_machine
from twin.core.design import PRESETS
from twin.evaluation.local import evaluate
from twin.studies.optimize import GASettings, optimize
from twin.core.output import atomic_write_text, write_json

COLUMNS = [("x_tr_max_mm", "x tr max (mm)"), ("x_tr_min_mm", "x tr min (mm)"), ("z_tr_max_mm", "z tr max (mm)"),
           ("z_tr_min_mm", "z tr min (mm)"), ("x_ss_amp_mm", "x ss amp (mm)"), ("z_ss_amp_mm", "z ss amp (mm)"),
           ("f1", "f1"), ("f2", "f2"), ("f3", "f3"), ("stepping_margin_N", "margin (N)")]


def table(rows: list[dict]) -> str:
    head = "| design | k | c | xs | zs | xd | zd | " + " | ".join(c for _, c in COLUMNS) + " | GA run |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        d, m = r["design"], r["metrics"]
        cells = [r["name"]] + [f"{d[k]:.5g}" for k in ("k", "c", "xs", "zs", "xd", "zd")]
        cells += [f"{m[k]:.3f}" if "mm" in k else f"{m[k]:.2f}" for k, _ in COLUMNS]
        cells.append(r.get("run", ""))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--population", type=int, default=50)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--machine", default=None, help="machine JSON or shipped name (default: rig, as the CLI)")
    ap.add_argument("--mode", default="paper,default", help="comma list of GA modes to run (default paper,default)")
    ap.add_argument("--out", default="recordings")
    ap.add_argument("--quick", action="store_true", help="population 4 x 2 generations: seconds, for the tests")
    args = ap.parse_args(argv)
    if args.quick:
        args.population, args.generations = 4, 2
    twin = load_model()
    machine = default_machine(twin, args.machine)
    space = space_mod.paper()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = ["paper", "paper-f1", "paper-f2", "paper-f3"]
    rows = [{"name": f"{n} (Table {'2' if n == 'paper' else '5'})", "design": PRESETS[n].as_dict(),
             "metrics": m.as_dict()} for n, m in zip(names, evaluate(twin, [PRESETS[n] for n in names], machine))]
    for mode in (m.strip() for m in args.mode.split(",")):
        for fitness in ("f1", "f2", "f3"):
            settings = GASettings(fitness=fitness, population=args.population, generations=args.generations,
                                  seed=args.seed, mode=mode)
            t0 = time.perf_counter()
            res = optimize(twin, space, settings, machine=machine)
            wall = time.perf_counter() - t0
            t = res.termination
            stop = f"stage {t['stage']}" if mode == "paper" else t["rule"]
            run = (f"{stop} at gen {t['generation']}, {res.evaluations} designs (best first at {res.best_evaluation}),"
                   f" {wall:.0f} s")
            print(f"{mode} {fitness}: {run}", file=sys.stderr, flush=True)
            rows.append({"name": f"twin GA {fitness} ({mode} mode)", "design": res.best_design.as_dict(),
                         "metrics": res.best_metrics.as_dict(), "run": run, "termination": t, "mode": mode,
                         "evaluations": res.evaluations, "best_evaluation": res.best_evaluation, "wall_s": wall})
            name = f"ga_{fitness}.json" if mode == "paper" else f"ga_{mode}_{fitness}.json"
            write_json(out / name, res.as_dict() | {"model": twin.where, "wall_s": wall})
    text = table(rows)
    atomic_write_text(out / "reproduce_paper.md", text + "\n")
    write_json(out / "reproduce_paper.json", {"settings": vars(args), "machine": machine.as_dict(), "rows": rows})
    print(text)


if __name__ == "__main__":
    main()
