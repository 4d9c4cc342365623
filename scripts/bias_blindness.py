"""What a bias table cannot see (docs/unbalance.md, "bias table"): the raw fit's gain (what the fit
reads over the unbalance held, kg m over kg m) of the measurement run `twin cycle` takes, on the
twin without noise, over the unbalance's starting angle and, on a 3D model, its axial offset.

A bias table (twin.measurement.unbalance.BiasTable) is computed at the machine's own angle and
offset and interpolated in the unbalance alone; how far the gain moves with what the drive cannot
see is how far a table-corrected estimate can be off for it.

    python scripts/bias_blindness.py            # washer2d and washer3d_floor, 8 angles, offsets -0.15 0 0.15 m
    python scripts/bias_blindness.py --quick    # washer2d, 2 angles, one mass (the tests)
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from twin import load_model
from twin.measurement.drive import measurement_profile
from twin.measurement.unbalance import BiasTable
from twin.model.twin_model import default_machine


def gains(name: str, masses_kg, angles_rad, offsets_m) -> dict:
    """{(angle, offset): gain per mass} on the model's own design and machine."""
    twin = load_model(name)
    machine = default_machine(twin)
    profile = measurement_profile()
    out = {}
    for a in angles_rad:
        for e in offsets_m:
            m = machine.replace(unbalance_angle_rad=a, unbalance_offset_m=e)
            table = BiasTable.compute(twin, twin.design, m, profile, masses_kg=tuple(masses_kg))
            out[a, e] = table.read_kg_m / table.held_kg_m
    return {"machine_angle_rad": machine.unbalance_angle_rad, "gains": out}


def report(name: str, masses_kg, result: dict, offsets_m) -> list[str]:
    g = result["gains"]
    angles = sorted({a for a, _ in g})
    lines = [f"{name}: the raw fit's gain at the measurement's plateau, by mass (kg)",
             "| angle (deg) | offset (m) | " + " | ".join(f"{m:g}" for m in masses_kg) + " |",
             "|---|---|" + "---|" * len(masses_kg)]
    for (a, e), row in sorted(g.items()):
        lines.append(f"| {math.degrees(a):.0f} | {e:g} | " + " | ".join(f"{x:.4f}" for x in row) + " |")
    at_zero = np.array([g[a, 0.0] for a in angles])
    spread = (at_zero.max(axis=0) - at_zero.min(axis=0)) / at_zero.mean(axis=0)
    lines.append(f"over the angles (offset 0): the gain moves by at most {100 * spread.max():.2f} % "
                 f"({', '.join(f'{m:g} kg {100 * s:.2f} %' for m, s in zip(masses_kg, spread))})")
    if len(offsets_m) > 1:
        a0 = min(angles, key=lambda a: abs(math.remainder(a - result["machine_angle_rad"], 2 * math.pi)))
        mid = np.array(g[a0, 0.0])
        worst = max((np.abs(np.array(g[a0, e]) - mid) / mid for e in offsets_m if e != 0.0), key=lambda d: d.max())
        i = int(np.argmax(worst))
        ends = ", ".join(f"{g[a0, e][i]:.3f} at {e:+g} m" for e in offsets_m if e != 0.0)
        lines.append(f"over the axial offsets (angle {math.degrees(a0):.0f} deg): up to {100 * worst.max():.1f} % "
                     f"at {masses_kg[i]:g} kg ({mid[i]:.3f} at the middle, {ends})")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="washer2d, 2 angles, one mass (seconds; the tests)")
    args = ap.parse_args(argv)
    if args.quick:
        runs = [("washer2d", (1.0,), np.radians([0.0, 180.0]), (0.0,))]
    else:
        angles = np.radians(np.arange(0.0, 360.0, 45.0))
        runs = [("washer2d", (0.3, 1.0, 1.8), angles, (0.0,)),
                ("washer3d_floor", (0.3, 1.0, 1.8), angles, (-0.15, 0.0, 0.15))]
    for name, masses, angles, offsets in runs:
        t0 = time.perf_counter()
        result = gains(name, masses, angles, offsets)
        print("\n".join(report(name, masses, result, offsets)))
        print(f"({time.perf_counter() - t0:.0f} s)\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
