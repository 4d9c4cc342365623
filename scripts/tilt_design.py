"""The tub's tilt as a design variable: optimise washer3d_floor's suspension with its cabinet held
still against the 3D stepping criteria, then stand the best design on its feet.

    python scripts/tilt_design.py [--quick] [--out recordings/tilt_design.md]

The held model (twin.model.twin_model.hold_cabinet: washer3d's tub and suspension, a cabinet that
cannot move, feet that carry the criteria) is what the optimiser evaluates: the paper's six plus
`tilt` (0 to 15 degrees), f3 worst over a 3D load set (unbalance mass x front / middle / rear x top
speed), a design dead in any case where a 3D criterion (translational, rotational or lift margin)
fails. The best design and the model's own then run on washer3d_floor, the cabinet free on its
feet: does the best one neither slide nor turn? A small GA budget (population x generations, stated
in the output); --quick is smaller still (for the tests: one case, 4 designs x 1 generation, a 3 s spin-up).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from twin import SimOptions, SpinProfile, Windows, load_model
from twin.core.output import atomic_write_text
from twin.evaluation.designs import DesignEvaluator
from twin.evaluation.loads import Case, LoadSet, evaluate_loads
from twin.model.twin_model import hold_cabinet
from twin.studies.optimize import GASettings, optimize

MASSES = {"nominal": 0.712, "heavy": 1.0}  # kg at 0.25 m
OFFSETS = {"front": -0.15, "middle": 0.0, "rear": 0.15}
SPEEDS = (900, 1400)
BUDGET = dict(population=12, generations=6)
QUICK = dict(population=4, generations=1)
# On feet, landing feet make force peaks depend on the step (docs/walking.md): the free cabinet runs
# at 2.5 ms without the step check, as the walking study does; the held one at the model's own step.
FREE_OPTIONS = SimOptions(timestep_s=0.0025, check_step="never")


def load_set(masses=MASSES, speeds=SPEEDS, offsets=OFFSETS) -> LoadSet:
    return LoadSet(tuple(Case(f"{m}-{where}-{rpm}", (("unbalance_mass_kg", mu), ("unbalance_offset_m", y)), rpm=rpm)
                         for m, mu in masses.items() for where, y in offsets.items() for rpm in speeds),
                   "scripts/tilt_design.py")


def table(title: str, result, free=None) -> list[str]:
    lines = [f"{title}", "", "| case | f3 (1/m) | translational margin (N) | rotational margin (N m) | lift margin (N) |"
             + (" on feet: slide (mm) | yaw (deg) | foot lift (mm) | moved |" if free else ""),
             "|---|---|---|---|---|" + ("---|---|---|---|" if free else "")]
    for k, (name, m) in enumerate(zip(result.names, result.metrics)):
        e = m.extra
        row = (f"| {name} | {m.f3:.2f} | {e['translational_margin_N']:.1f} | {e['rotational_margin_Nm']:.1f} | "
               f"{e['lift_margin_N']:.1f} |" if m.status == "ok" else f"| {name} | {m.status} | | | |")
        if free:
            f = free.metrics[k]
            fe = f.extra
            row += (f" {fe['cabinet_slide_mm']:.3f} | {fe['cabinet_yaw_deg']:.3f} | {fe['foot_lift_mm']:.3f} | "
                    f"{'walks' if fe['walked'] else ''}{' turns' if fe['turned'] else ''}{'no' if not (fe['walked'] or fe['turned']) else ''} |"
                    if f.status == "ok" else f" {f.status} | | | |")
        lines.append(row)
    return lines


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a tiny budget (seconds), for the tests")
    ap.add_argument("--out", default="recordings/tilt_design.md")
    args = ap.parse_args(argv)
    budget = QUICK if args.quick else BUDGET
    free = load_model("washer3d_floor")
    held = hold_cabinet(free)
    loads = load_set() if not args.quick else load_set({"heavy": 1.0}, (1400,), {"front": OFFSETS["front"]})
    profile, windows = SpinProfile(), Windows()
    if args.quick:  # a short spin-up: the same code, a quarter of the steps
        profile, windows = SpinProfile(duration_s=3.0, tau_s=0.3), Windows(transient=(0.0, 1.5), steady=(2.0, 3.0))
    start = time.perf_counter()
    settings = GASettings(fitness="f3", seed=1, **budget)
    evaluator = DesignEvaluator(held, held.machine, profile, windows, SimOptions(), loads=loads, how="worst")
    result = optimize(held, held.space(), settings, held.machine, profile, windows, evaluator=evaluator)
    best = result.best_design
    own = held.design
    lines = [f"GA on washer3d_floor with its cabinet held: population {budget['population']}, "
             f"{budget['generations']} generations, seed 1, f3 worst over {len(loads)} cases "
             f"({', '.join(loads.names)}); a design dead in any case where a 3D criterion fails.", "",
             "best design: " + ", ".join(f"{k} {v:.6g}" for k, v in best.items()) + f" (tilt {math.degrees(best.tilt):.2f} deg)",
             ""]
    flat = best.replace(tilt=0.0)  # does the tilt matter? the best design with the tub upright
    for title, d in (("the model's own design", own), ("the best design", best),
                     ("the best design with its tilt set to 0", flat)):
        h = evaluate_loads(held, [d], loads, profile=profile, windows=windows)[0]
        f = evaluate_loads(free, [d], loads, profile=profile, windows=windows, options=FREE_OPTIONS)[0]
        moved = [n for n, m in zip(f.names, f.metrics) if m.status != "ok" or m.extra["walked"] or m.extra["turned"]]
        lines += table(f"{title}: held (criteria) and on its feet (washer3d_floor)", h, f)
        lines += ["", f"criteria: {'all hold' if h.stepping_ok else 'fail in ' + ', '.join(h.dead_cases)}; "
                  f"worst f3 {h.fitness('f3'):.2f} 1/m; on its feet: "
                  + ("neither slides nor turns in any case" if not moved else "moves in " + ", ".join(moved)), ""]
    lines.append(f"({time.perf_counter() - start:.0f} s)")
    text = "\n".join(lines)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, text + "\n")
    print(text)


if __name__ == "__main__":
    main()
