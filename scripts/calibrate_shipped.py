"""Regenerate the shipped machines models/rig.json and models/paper-sim.json and print the
Table-2 comparison of docs/calibration.md (the paper's Table 2, docs/paper.md).

    .venv/bin/python scripts/calibrate_shipped.py            # fits both, writes both, prints tables
    .venv/bin/python scripts/calibrate_shipped.py --check    # only evaluates the shipped files
    .venv/bin/python scripts/calibrate_shipped.py --quick --out DIR   # one short rig fit into DIR, then --check

Both fits use the paper's original design and its ramp (tau = 1.8 s), so `--machine rig` works
with every command's default profile. The --fit-tau variant of the rig fit is printed for
comparison but not shipped (its tau would have to be passed by hand).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fit(argv: list[str]) -> str:
    from twin.cli import main
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["calibrate", *argv])
    if rc != 0:
        sys.exit(f"twin calibrate {' '.join(argv)} failed with status {rc}")
    return out.getvalue()


def comparison() -> str:
    from twin import evaluate, load_model
    from twin.studies.calibrate import TABLE2, TABLE2_KEYS, TABLE2_LABELS
    from twin.core.design import preset
    from twin.core.machine import Machine

    twin = load_model()
    rig = Machine.load(ROOT / "models" / "rig.json")
    sim = Machine.load(ROOT / "models" / "paper-sim.json")
    default, m_rig, m_sim = evaluate(twin, [preset("paper")], [twin.machine, rig, sim])
    meas, paper = TABLE2["rig"], TABLE2["paper-sim"]
    lines = ["| mm | measurement | paper's simulation | abs. error (paper) | twin (rig) | abs. error (twin) "
             "| rel. error (twin) | closer than paper, within 10 % |",
             "|---|---|---|---|---|---|---|---|"]
    ok_all = True
    for k in TABLE2_KEYS:
        t, p, y = meas[k], paper[k], getattr(m_rig, k)
        ep, et = abs(p - t), abs(y - t)
        ok = et < ep and et <= 0.1 * abs(t)
        ok_all &= ok
        lines.append(f"| {TABLE2_LABELS[k]} | {t:.2f} | {p:.2f} | {ep:.2f} | {y:.2f} | {et:.2f} | "
                     f"{100 * et / abs(t):.1f} % | {'yes' if ok else 'NO'} |")
    lines.append(f"\nbar met on every entry: {'yes' if ok_all else 'NO'}")
    lines += ["", "| mm | paper's simulation | twin (paper-sim fit) | abs. error | rel. error | "
              "twin, default machine (uncalibrated) |", "|---|---|---|---|---|---|"]
    for k in TABLE2_KEYS:
        p, y, d = paper[k], getattr(m_sim, k), getattr(default, k)
        lines.append(f"| {TABLE2_LABELS[k]} | {p:.2f} | {y:.2f} | {abs(y - p):.2f} | "
                     f"{100 * abs(y - p) / abs(p):.1f} % | {d:.2f} |")
    lines += ["", "machines (group mass, unbalance m_u at r, m_u r, beta0):"]
    for name, m in (("rig", rig), ("paper-sim", sim), ("default", twin.machine)):
        lines.append(f"  {name:<10} m = {m.group_mass_kg:.3f} kg, m_u = {m.unbalance_mass_kg:.4f} kg at "
                     f"r = {m.unbalance_radius_m:g} m, m_u r = {m.unbalance_mass_kg * m.unbalance_radius_m:.5f} kg m, "
                     f"m_u r / m = {1e3 * m.unbalance_mass_kg * m.unbalance_radius_m / m.group_mass_kg:.3f} mm, "
                     f"beta0 = {m.unbalance_angle_rad:.4f} rad, M = {m.machine_mass_kg:.3f} kg")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="skip the fits; evaluate the shipped files")
    ap.add_argument("--quick", action="store_true",
                    help="one rig fit of 1 start and 3 residual evaluations on a 1.5 s spin-up into --out (never "
                         "models/), then the shipped files' comparison (seconds, for the tests)")
    ap.add_argument("--out", default="recordings", help="--quick: folder for its fitted machine")
    args = ap.parse_args(argv)
    if args.quick:
        out = Path(args.out).absolute() / "rig-quick.json"
        print(fit(["--target", "rig", "--starts", "1", "--max-nfev", "3", "--duration", "1.5", "--tau", "0.15",
                   "--transient", "0:0.75", "--steady", "1:1.5", "--out", str(out)]))
        args.check = True
    os.chdir(ROOT)  # the machine files record a command with repository-relative paths
    if not args.check:
        print(fit(["--target", "rig", "--out", "models/rig.json"]))
        print(fit(["--target", "paper-sim", "--out", "models/paper-sim.json"]))
        print("--- rig with --fit-tau (not shipped) ---")
        print(fit(["--target", "rig", "--fit-tau"]))
    print(comparison())


if __name__ == "__main__":
    main()
