"""Do the 3D stepping criteria predict what the whole machine on its feet does? washer3d_floor answers.

    python scripts/walking3d.py [--quick] [--out recordings/walking3d.md]

Over unbalance mass, where the load sits along the drum (front, middle, rear), floor friction and
spin speed (one batched evaluation), each run's 3D criteria (translational_margin_N,
rotational_margin_Nm, lift_margin_N, from the forces and moments the group puts on the cabinet)
and the paper's planar criterion (stepping_margin_N) are held against the contact simulation:
did the cabinet slide (walked: > 1 mm), turn (turned: its farthest foot moved > 1 mm by the
rotation) or lift a foot (lifted: > 0.1 mm; and did a foot leave the floor, its normal force
reaching 0)? Then, for a few loads, the first top speed at which each criterion fails and each
kind of motion starts. Prints markdown tables; --quick runs a small
subset (for the tests).
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

from twin import SimOptions, SpinProfile, evaluate, load_model
from twin.core.output import atomic_write_text

MASSES = (1.0, 1.4, 1.8)  # kg at 0.25 m
OFFSETS = {"front": -0.15, "middle": 0.0, "rear": 0.15}  # m along the drum axis (+ towards the rear)
FRICTIONS = (0.15, 0.2, 0.3)
SPEEDS = (800, 1100, 1400)  # rpm, the ramp's top speed
ONSET_LOADS = ((1.0, "front"), (1.4, "front"), (1.4, "middle"), (2.0, "front"))  # (kg, where)
ONSET_SPEEDS = tuple(range(500, 1601, 100))
# Feet that lift land again: the impacts make force peaks and slide distances depend on the step, so
# the step check (which compares them) would refuse most runs that lift. The study runs at 2.5 ms
# (inside the spin servo's validated envelope up to 1900 rpm) without it, and repeats every run at
# half the step to count the verdicts (walks / turns / lifts / holds, criteria fail / hold) that change.
OPTIONS = SimOptions(timestep_s=0.0025, check_step="never")
HALF = SimOptions(timestep_s=0.00125, check_step="never")
QUICK = dict(masses=(1.8,), frictions=(0.2,), speeds=(1400,), onset_loads=((1.4, "front"),), onset_speeds=(900, 1500))


def says(m) -> str:
    """What the 3D criteria say of a run: the margins that fail, or holds."""
    e = m.extra
    fails = [name for name, key in (("slides", "translational_margin_N"), ("turns", "rotational_margin_Nm"),
                                    ("lifts", "lift_margin_N")) if not e[key] > 0]
    return " + ".join(fails) or "holds"


def shows(m) -> str:
    """What the feet did: walked, turned, lifted, or held."""
    e = m.extra
    got = [name for name, key in (("walks", "walked"), ("turns", "turned"), ("lifts", "lifted")) if e[key]]
    return " + ".join(got) or "holds"


def left_floor(m) -> bool:
    """A foot's normal force reached 0 (a foot that rises 0.1 mm may still press on the floor: the
    soft contact's compression changes with its load)."""
    return not min(m.extra[f"foot{i}_min_normal_N"] for i in range(1, 5)) > 0


def moved(m) -> bool:
    return bool(m.extra["walked"] or m.extra["turned"])


def agreement(runs, got) -> list[str]:
    lines = ["| friction | top speed (rpm) | unbalance (kg) | load | planar margin (N) | translational margin (N) | "
             "rotational margin (N m) | lift margin (N) | 3D criteria | slide (mm) | yaw (deg) | foot lift (mm) | "
             "least foot normal force (N) | physics | 3D agree | planar agree |",
             "|" + "---|" * 16]
    counts = {"3d": [0, 0, 0, 0], "planar": [0, 0, 0, 0], "slide": [0, 0, 0, 0], "turn": [0, 0, 0, 0],
              "lift": [0, 0, 0, 0], "contact": [0, 0, 0, 0]}

    def count(key, predicted, happened):
        # [says fails and it moves, says holds and it holds, says fails but it holds, says holds but it moves]
        counts[key][0 if predicted and happened else 1 if not predicted and not happened else
                    2 if predicted else 3] += 1
        return predicted == happened

    for (fc, rpm, mu, where), m in zip(runs, got):
        if m.status != "ok":
            lines.append(f"| {fc:g} | {rpm} | {mu:g} | {where} | {m.status} |" + " |" * 11)
            continue
        e = m.extra
        fails3d = says(m) != "holds"
        a3 = count("3d", fails3d, moved(m))
        ap = count("planar", not m.stepping_margin_N > 0, moved(m))
        count("slide", not e["translational_margin_N"] > 0, e["walked"])
        count("turn", not e["rotational_margin_Nm"] > 0, e["turned"])
        count("lift", not e["lift_margin_N"] > 0, e["lifted"])
        least = min(e[f"foot{i}_min_normal_N"] for i in range(1, 5))
        count("contact", not e["lift_margin_N"] > 0, left_floor(m))
        lines.append(f"| {fc:g} | {rpm} | {mu:g} | {where} | {m.stepping_margin_N:.1f} | "
                     f"{e['translational_margin_N']:.1f} | {e['rotational_margin_Nm']:.1f} | {e['lift_margin_N']:.1f} | "
                     f"{says(m)} | {e['cabinet_slide_mm']:.3f} | {e['cabinet_yaw_deg']:.3f} | {e['foot_lift_mm']:.3f} | "
                     f"{least:.1f} | {shows(m)} | {'yes' if a3 else 'NO'} | {'yes' if ap else 'NO'} |")
    n = sum(m.status == "ok" for m in got)
    names = {"3d": "3D criteria (any margin <= 0) against the cabinet moving (walked or turned)",
             "planar": "planar criterion (stepping_margin_N <= 0) against the cabinet moving",
             "slide": "translational margin against walked", "turn": "rotational margin against turned",
             "lift": "lift margin against lifted (a foot rose > 0.1 mm)",
             "contact": "lift margin against a foot leaving the floor (its normal force reached 0)"}
    lines.append("")
    for key, text in names.items():
        c = counts[key]
        lines.append(f"- {text}: says fails and it does {c[0]}; says holds and it holds {c[1]}; "
                     f"says fails but it holds {c[2]}; says holds but it does {c[3]} (of {n})")
    return lines


def run(model, design, machines, profiles, half: bool):
    """The runs at the study's step, and (half) again at half of it: (metrics, half-step metrics or None)."""
    got = evaluate(model, [design], machines, profiles, options=OPTIONS)
    return got, (evaluate(model, [design], machines, profiles, options=HALF) if half else None)


def stability(got, again) -> str:
    """How many verdicts stay the same at half the step."""
    pairs = [(a, b) for a, b in zip(got, again) if a.status == b.status == "ok"]
    crit = sum(says(a) == says(b) and (a.stepping_margin_N > 0) == (b.stepping_margin_N > 0) for a, b in pairs)
    phys = sum(shows(a) == shows(b) for a, b in pairs)
    return (f"at half the step ({HALF.timestep_s * 1e3:g} ms) the criteria's verdicts are unchanged in {crit} and the "
            f"physics' in {phys} of {len(pairs)} runs ok at both steps ({len(got) - len(pairs)} not)")


def onset(model, design, loads, speeds, half: bool) -> list[str]:
    """The first top speed at which each criterion fails and each motion starts, per load."""
    runs = [(mu, where, rpm) for (mu, where) in loads for rpm in speeds]
    machines = [model.machine.replace(unbalance_mass_kg=mu, unbalance_offset_m=OFFSETS[where]) for mu, where, _ in runs]
    got, again = run(model, design, machines, [SpinProfile(rpm=rpm) for *_, rpm in runs], half)
    lines = ["| unbalance (kg) | load | criterion: slides | criterion: turns | criterion: lifts | planar criterion | "
             "physics: walks | physics: turns | physics: a foot leaves the floor |", "|---|---|---|---|---|---|---|---|---|"]
    tests = (lambda m: not m.extra["translational_margin_N"] > 0, lambda m: not m.extra["rotational_margin_Nm"] > 0,
             lambda m: not m.extra["lift_margin_N"] > 0, lambda m: not m.stepping_margin_N > 0,
             lambda m: m.extra["walked"], lambda m: m.extra["turned"], left_floor)
    for mu, where in loads:
        mine = [(rpm, m) for (a, b, rpm), m in zip(runs, got) if (a, b) == (mu, where) and m.status == "ok"]
        cells = []
        for test in tests:
            first = next((rpm for rpm, m in mine if test(m)), None)
            cells.append(f"{first} rpm" if first is not None else f"none up to {speeds[-1]}")
        lines.append(f"| {mu:g} | {where} | " + " | ".join(cells) + " |")
    if again is not None:
        lines += ["", stability(got, again)]
    return lines


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a small subset (seconds), for the tests")
    ap.add_argument("--out", default="recordings/walking3d.md")
    args = ap.parse_args(argv)
    q = QUICK if args.quick else {}
    masses, frictions = q.get("masses", MASSES), q.get("frictions", FRICTIONS)
    speeds = q.get("speeds", SPEEDS)
    model = load_model("washer3d_floor")
    design = model.design
    start = time.perf_counter()
    runs = list(itertools.product(frictions, speeds, masses, OFFSETS))
    machines = [model.machine.replace(unbalance_mass_kg=mu, unbalance_offset_m=OFFSETS[where], friction=fc)
                for fc, _, mu, where in runs]
    got, again = run(model, design, machines, [SpinProfile(rpm=rpm) for _, rpm, _, _ in runs], not args.quick)
    lines = [f"washer3d_floor, its own design ({', '.join(f'{k} {v:g}' for k, v in design.items())}), "
             f"its machine ({model.machine.group_mass_kg:g} kg group in a {model.machine.machine_mass_kg:g} kg "
             f"machine), the paper's ramp to each top speed over 12 s, step {OPTIONS.timestep_s * 1e3:g} ms", ""]
    lines += agreement(runs, got)
    if again is not None:
        lines += ["", stability(got, again)]
    onset_speeds = q.get("onset_speeds", ONSET_SPEEDS)
    onset_loads = q.get("onset_loads", ONSET_LOADS)
    lines += ["", "First top speed (of " + ", ".join(str(s) for s in onset_speeds) + " rpm) at which each criterion "
              f"fails and each motion starts, friction {model.machine.friction:g}:", ""]
    lines += onset(model, design, onset_loads, onset_speeds, not args.quick)
    total = (len(runs) + len(onset_loads) * len(onset_speeds)) * (1 if args.quick else 2)
    lines += ["", f"({total} runs in {time.perf_counter() - start:.0f} s)"]
    text = "\n".join(lines)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, text + "\n")
    print(text)


if __name__ == "__main__":
    main()
