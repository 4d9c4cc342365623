"""Does the paper's stepping criterion predict walking? The floor model (washer2d_floor) answers.

    python scripts/walking.py [--design paper] [--out recordings/walking.md] [--quick]

Sweeps unbalance mass and floor friction (one batched evaluation), and for each run compares the
paper's force criterion (the paper's eq. 21, docs/paper.md: stepping_margin_N > 0 means no stepping) with what the
physics shows on the cabinet's four feet: slide (cabinet moved > 1 mm) and lift-off (a foot rose
> 0.1 mm). Prints a markdown table and a confusion count; also the 3D model's rocking for front,
middle and rear loads. --quick: two masses at one friction, and the front load only (the tests).
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

from twin import evaluate, load_model
from twin.core.design import preset
from twin.core.output import atomic_write_text

MASSES = (0.4, 0.712, 1.0, 1.2, 1.4, 1.6, 2.0, 2.5, 3.0)  # kg at 0.25 m
FRICTIONS = (0.15, 0.2, 0.3)
QUICK = {"masses": (0.712, 2.0), "frictions": (0.2,), "offsets": (-0.15,)}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", default="paper")
    ap.add_argument("--out", default="recordings/walking.md")
    ap.add_argument("--quick", action="store_true", help="a small subset (seconds), for the tests")
    args = ap.parse_args(argv)
    q = QUICK if args.quick else {}
    floor = load_model("washer2d_floor")
    design = preset(args.design)
    runs = [floor.machine.replace(unbalance_mass_kg=mu, friction=fc)
            for fc, mu in itertools.product(q.get("frictions", FRICTIONS), q.get("masses", MASSES))]
    got = evaluate(floor, [design], runs)
    lines = ["| friction | unbalance (kg) | stepping margin (N) | criterion | max slide (mm) | foot lift (mm) | physics |"
             " agree |", "|---|---|---|---|---|---|---|---|"]
    counts = {}
    for m, r in zip(runs, got):
        e = r.extra
        says = "steps" if not r.stepping_margin_N > 0 else "holds"  # the paper's criterion alone (eq. 21)
        shows = "walks" if e["walked"] else ("lifts" if e["lifted"] else "holds")
        agree = (says == "steps") == (shows != "holds")
        counts[(says, shows != "holds")] = counts.get((says, shows != "holds"), 0) + 1
        lines.append(f"| {m.friction:g} | {m.unbalance_mass_kg:g} | {r.stepping_margin_N:.1f} | {says} | "
                     f"{e['cabinet_slide_mm']:.3f} | {e['foot_lift_mm']:.3f} | {shows} | {'yes' if agree else 'NO'} |")
    lines += ["", f"criterion says steps and the cabinet moves: {counts.get(('steps', True), 0)}; "
              f"says holds and it holds: {counts.get(('holds', False), 0)}; "
              f"says steps but it holds: {counts.get(('steps', False), 0)}; "
              f"says holds but it moves: {counts.get(('holds', True), 0)} (of {len(runs)})"]
    w3 = load_model("washer3d")
    offsets = q.get("offsets", (-0.15, 0.0, 0.15))
    loads = [w3.machine.replace(unbalance_offset_m=y) for y in offsets]
    lines += ["", "| washer3d load | rock about x, steady (deg) | drum-axis tilt max (deg) | roll about y max (deg) |"
              " front x / z steady (mm) | rear x / z steady (mm) | tub centre x / z steady (mm) |",
              "|---|---|---|---|---|---|---|"]
    names = {-0.15: "front (y = -0.15 m)", 0.0: "middle", 0.15: "rear (y = +0.15 m)"}
    for name, m in zip((names[y] for y in offsets), evaluate(w3, [design], loads)):
        e = m.extra
        lines.append(f"| {name} | {e['rock_x_ss_amp_deg']:.3f} | {e['tilt_max_deg']:.3f} | {e['roll_y_max_deg']:.3f} | "
                     f"{e['front_x_ss_amp_mm']:.3f} / {e['front_z_ss_amp_mm']:.3f} | "
                     f"{e['rear_x_ss_amp_mm']:.3f} / {e['rear_z_ss_amp_mm']:.3f} | "
                     f"{m.x_ss_amp_mm:.3f} / {m.z_ss_amp_mm:.3f} |")
    text = "\n".join(lines)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, text + "\n")
    print(text)


if __name__ == "__main__":
    main()
