"""Convergence study: twin's MuJoCo metrics against the solve_ivp reference, per integrator and dt,
and the step envelope the twin trusts without a check (twin.sim.checks.ENVELOPE).

    python scripts/convergence.py [--out recordings/convergence.json] [--quick]

Prints two markdown tables:
1. integrator, dt: worst relative error over 14 design/machine pairs at 900 rpm and the Table-2
   measures, radial max and f1-f3; worst error of the stepping margin (N, it crosses zero); time
   per design in a 64-design batch. docs/accuracy.md's table and twin's default come from it.
2. the envelope: every (design, machine, top speed, dt) run of RK4 with its dimensionless step
   numbers (spin = top speed x dt, servo = kv gear^2 dt / I_drum, suspension = sqrt(sum k / m) dt)
   and its worst error; the largest numbers for which every run at or below them stays within
   0.5 % are the envelope.
--quick: one design and machine, RK4 at 5 ms, the envelope at 900 rpm and one step, on a 3 s spin-up
(seconds, for the tests; the numbers are not the study's).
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

from twin import Design, Machine, SimOptions, SpinProfile, Windows, evaluate, load_model  # noqa: E402
from twin.core.design import PRESETS  # noqa: E402
from twin.sim.simulation import ENVELOPE, build_models, step_numbers  # noqa: E402

KEYS = ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm",
        "radial_max_mm", "f1", "f2", "f3")
# Spread over the gene ranges of the paper (docs/paper.md) (low/high corners and the paper's designs).
DESIGNS = [
    PRESETS["paper"], PRESETS["paper-f1"], PRESETS["paper-f2"], PRESETS["paper-f3"],
    Design(k=5000, c=150, xs=0.03, zs=0.09, xd=0.03, zd=0.10),
    Design(k=7500, c=400, xs=0.1301, zs=0.2328, xd=0.1301, zd=0.207),
    Design(k=7500, c=150, xs=0.1301, zs=0.09, xd=0.03, zd=0.207),
]
# Beyond the paper's ranges, for the suspension number: springs 3x stiffer than the stiffest level.
STIFF = [Design(k=22500, c=400, xs=0.1301, zs=0.2328, xd=0.1301, zd=0.207),
         Design(k=22500, c=150, xs=0.03, zs=0.09, xd=0.03, zd=0.10)]
MACHINES = [Machine(), Machine(group_mass_kg=55.0, unbalance_mass_kg=1.2, unbalance_radius_m=0.22,
                               unbalance_angle_rad=1.0)]
GRID = [("rk4", [0.001, 0.002, 0.004, 0.005, 0.00625]),
        ("implicitfast", [0.0005, 0.001, 0.002]),
        ("euler", [0.0005, 0.001, 0.002])]
ENVELOPE_RPM = (900.0, 1200.0, 1400.0)
ENVELOPE_DT = (0.002, 0.004, 0.005, 0.00625, 0.008)
TOLERANCE_PCT = 0.5
QUICK_RUN = (SpinProfile(duration_s=3.0, tau_s=0.3), Windows(transient=(0.0, 1.5), steady=(2.0, 3.0)))


def worst(got, ref) -> tuple[float, str, float]:
    errs, margin = {}, 0.0
    for g, r in zip(got, ref):
        margin = max(margin, abs(g.stepping_margin_N - r.stepping_margin_N))
        for k in KEYS:
            e = abs(getattr(g, k) - getattr(r, k)) / abs(getattr(r, k)) * 100
            errs[k] = max(errs.get(k, 0.0), e if np.isfinite(e) else np.inf)
    k = max(errs, key=errs.get)
    return errs[k], k, margin


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="recordings/convergence.json")
    ap.add_argument("--quick", action="store_true", help="one design, one step, a 3 s spin-up (seconds, for the tests)")
    args = ap.parse_args(argv)
    twin = load_model()
    out = {"table": [], "envelope": []}
    profile, windows = QUICK_RUN if args.quick else (SpinProfile(), None)
    designs, machines = (DESIGNS[:1], MACHINES[:1]) if args.quick else (DESIGNS, MACHINES)
    envelope_groups = (designs,) if args.quick else (DESIGNS, STIFF)
    grid = [("rk4", [0.005])] if args.quick else GRID
    pairs = [(d, m) for m in machines for d in designs]
    ref = [reference_metrics(d, m, profile, windows) for d, m in pairs]
    print("| integrator | dt (ms) | worst error (%) | worst measure | stepping margin error (N) "
          "| ms per design (batch of 64) |")
    print("|---|---|---|---|---|---|")
    batch_n = 4 if args.quick else 64
    for integrator, dts in grid:
        for dt in dts:
            opts = SimOptions(timestep_s=dt, integrator=integrator, check_step="never")
            got = evaluate(twin, [d for d, _ in pairs], [m for _, m in pairs], profile, windows, options=opts)
            err, key, margin = worst(got, ref)
            batch = [pairs[i % len(pairs)][0] for i in range(batch_n)]
            t0 = time.perf_counter()
            evaluate(twin, batch, profile=profile, windows=windows, options=opts)
            ms = (time.perf_counter() - t0) / batch_n * 1e3
            out["table"].append(dict(integrator=integrator, dt_s=dt, worst_error_pct=err, worst_measure=key,
                                     margin_error_N=margin, ms_per_design=ms))
            print(f"| {integrator} | {dt * 1e3:g} | {err:.3f} | {key} | {margin:.3f} | {ms:.1f} |", flush=True)

    rpms = (900.0,) if args.quick else ENVELOPE_RPM
    dts = (0.005,) if args.quick else ENVELOPE_DT
    print("\n| top rpm | dt (ms) | spin | servo | suspension | worst error (%) | worst measure |")
    print("|---|---|---|---|---|---|---|")
    for rpm in rpms:
        prof = profile.replace(rpm=rpm)
        for group_designs in envelope_groups:
            ps = [(d, m) for m in machines for d in group_designs]
            rf = [reference_metrics(d, m, prof, windows) for d, m in ps]
            for dt in dts:
                opts = SimOptions(timestep_s=dt, integrator="rk4", check_step="never")
                got = evaluate(twin, [d for d, _ in ps], [m for _, m in ps], prof, windows, options=opts)
                models = build_models(twin, [d for d, _ in ps], [m for _, m in ps], opts)
                nums = [step_numbers(mm, prof, twin) for mm in models]
                for (d, m), g, r, n in zip(ps, got, rf, nums):
                    err, key, _ = worst([g], [r])
                    out["envelope"].append(dict(rpm=rpm, dt_s=dt, design=d.as_dict(), machine=m.as_dict(),
                                                error_pct=err, measure=key, **n))
                group = [e for e in out["envelope"][-len(ps):]]
                e = max(group, key=lambda r: r["error_pct"])
                print(f"| {rpm:g} | {dt * 1e3:g} | {max(r['spin'] for r in group):.3f} | "
                      f"{max(r['servo'] for r in group):.3f} | {max(r['suspension'] for r in group):.3f} | "
                      f"{e['error_pct']:.3f} | {e['measure']} |", flush=True)
    rows = out["envelope"]
    ok = [r for r in rows if r["error_pct"] <= TOLERANCE_PCT]
    bad = [r for r in rows if r["error_pct"] > TOLERANCE_PCT]
    print(f"\n{len(ok)} of {len(rows)} envelope runs within {TOLERANCE_PCT} %.")
    env = ENVELOPE["rk4"]
    inside = [r for r in rows if all(r[k] <= env[k] * (1 + 1e-9) for k in env)]
    worst_inside = max((r["error_pct"] for r in inside), default=float("nan"))
    print(f"twin.sim.checks.ENVELOPE['rk4'] = {env}: {len(inside)} runs inside it, worst error "
          f"{worst_inside:.3f} %" + (" (within the tolerance)" if worst_inside <= TOLERANCE_PCT else " (TOO LARGE)"))
    if bad:
        least = min(bad, key=lambda r: r["spin"])
        print(f"the smallest spin number with an error above {TOLERANCE_PCT} %: {least['spin']:.3f} "
              f"({least['rpm']:g} rpm, dt {least['dt_s'] * 1e3:g} ms, {least['error_pct']:.3f} % on {least['measure']})")
    out["envelope_rk4"] = env
    out["worst_inside_pct"] = worst_inside
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
