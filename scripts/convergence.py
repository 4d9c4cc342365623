"""Convergence study: twin's MuJoCo metrics against the solve_ivp reference, per integrator and dt.

    python scripts/convergence.py [--out recordings/convergence.json]

Prints a markdown table (integrator, dt, worst relative error over 14 design/machine pairs and the
Table-2 measures, radial max and f1-f3; worst absolute error of the stepping margin, which crosses
zero; time per design in a 64-design batch on this machine). The README's table and twin's default come from it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference_ode import reference_metrics  # noqa: E402

from twin import Design, Machine, SimOptions, SpinProfile, evaluate, load_model  # noqa: E402
from twin.design import PRESETS  # noqa: E402

KEYS = ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm",
        "radial_max_mm", "f1", "f2", "f3")
# Spread over the gene ranges of PAPER.md section 3 (low/high corners and the paper's designs).
DESIGNS = [
    PRESETS["paper"], PRESETS["paper-f1"], PRESETS["paper-f2"], PRESETS["paper-f3"],
    Design(k=5000, c=150, xs=0.03, zs=0.09, xd=0.03, zd=0.10),
    Design(k=7500, c=400, xs=0.1301, zs=0.2328, xd=0.1301, zd=0.207),
    Design(k=7500, c=150, xs=0.1301, zs=0.09, xd=0.03, zd=0.207),
]
MACHINES = [Machine(), Machine(group_mass_kg=55.0, unbalance_mass_kg=1.2, unbalance_radius_m=0.22,
                               unbalance_angle_rad=1.0)]
GRID = [("rk4", [0.001, 0.002, 0.004, 0.005, 0.00625]),
        ("implicitfast", [0.0005, 0.001, 0.002]),
        ("euler", [0.0005, 0.001, 0.002])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="recordings/convergence.json")
    args = ap.parse_args()
    twin = load_model()
    profile = SpinProfile()
    pairs = [(d, m) for m in MACHINES for d in DESIGNS]
    ref = [reference_metrics(d, m, profile) for d, m in pairs]
    rows = []
    print("| integrator | dt (ms) | worst error (%) | worst measure | stepping margin error (N) "
          "| ms per design (batch of 64) |")
    print("|---|---|---|---|---|---|")
    for integrator, dts in GRID:
        for dt in dts:
            opts = SimOptions(timestep_s=dt, integrator=integrator)
            got = evaluate(twin, [d for d, _ in pairs], [m for _, m in pairs], profile, options=opts)
            errs, margin_err = {}, 0.0
            for g, r in zip(got, ref):
                margin_err = max(margin_err, abs(g.stepping_margin_N - r.stepping_margin_N))
                for k in KEYS:
                    e = abs(getattr(g, k) - getattr(r, k)) / abs(getattr(r, k)) * 100
                    errs[k] = max(errs.get(k, 0.0), e if np.isfinite(e) else np.inf)
            batch = [pairs[i % len(pairs)][0] for i in range(64)]
            t0 = time.perf_counter()
            evaluate(twin, batch, profile=profile, options=opts)
            ms = (time.perf_counter() - t0) / 64 * 1e3
            worst = max(errs, key=errs.get)
            rows.append(dict(integrator=integrator, dt_s=dt, worst_error_pct=errs[worst], worst_measure=worst,
                             errors_pct=errs, margin_error_N=margin_err, ms_per_design=ms))
            print(f"| {integrator} | {dt * 1e3:g} | {errs[worst]:.3f} | {worst} | {margin_err:.3f} | {ms:.1f} |",
                  flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
