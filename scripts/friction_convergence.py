"""Friction dampers: twin's MuJoCo frictionloss against an ideal Coulomb reference, per integrator,
step and friction solref; the cheapest setting within 3 % is what the friction models ship with.

    python scripts/friction_convergence.py [--out recordings/friction_convergence.json] [--quick]

The reference (tests/reference_ode.py) integrates the planar equations with the damper friction
F tanh(v / v_eps) by LSODA; v_eps = 3e-5 m/s (its convergence is printed: v_eps = 1e-4 beside it).
Designs: an asymmetric slide-only layout (tests/planar_models.py) with 20, 40 and 80 N per damper,
and washer2d_sidemotor (rolling tub, side motor, gravity, xml rest lengths) at three designs.
Prints a markdown table: integrator, dt, solreffriction time constant, worst relative error over
the designs and the Table-2 measures and f3, the worst stepping-margin error as % of M g fc, and
the time per design (one batch per model), then the cheapest setting within 3 %. --quick: the
shipped setting alone, one design of the slide layout, a 1 s spin-up, the reference at rtol 1e-5
(seconds, for the tests; the numbers are not the study's).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from planar_models import Layout, Link, sidemotor_group  # noqa: E402
from reference_ode import reference_metrics  # noqa: E402

from twin import SimOptions, SpinProfile, TwinModel, Windows, evaluate, load_model  # noqa: E402
from twin.core.units import GRAVITY  # noqa: E402
from twin.model.twin_model import models_dir  # noqa: E402

KEYS = ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm", "f3")
TOLERANCE_PCT = 3.0
V_EPS = 3e-5
VARS = '<text name="twin:variables" data="fric"/><text name="twin:var:fric" data="d_r.frictionloss d_l.frictionloss"/>'
GRID = [("rk4", dt, tc) for dt in (0.001, 0.0005, 0.00025) for tc in (0.02, 0.005, 0.002)]
GRID += [("implicitfast", dt, tc) for dt in (0.002, 0.001, 0.0005, 0.00025) for tc in (0.005, 0.002, 0.001)]
SHIPPED = ("implicitfast", 0.00025, 0.002)  # what the friction models ship with
QUICK_RUN = (SpinProfile(duration_s=1.0, tau_s=0.1), Windows(transient=(0.0, 0.5), steady=(0.6, 1.0)))


def layout(friction: float = 40.0, solref: float = 0.002) -> Layout:
    """An asymmetric front-loader on slides: unequal hangers, friction dampers (tests/planar_models)."""
    links = (Link("s_r", (0.1, 0.26), (0.075, 0.19), k=6000), Link("s_l", (-0.12, 0.25), (-0.09, 0.12), k=8500),
             Link("d_r", (0.12, -0.26), (0.05, -0.21), c=30, friction=friction),
             Link("d_l", (-0.1, -0.25), (-0.1, -0.18), c=30, friction=friction))
    return Layout(tub_m=34.288, links=links, friction_solref=f"{solref!r} 1", custom=VARS)


def cases():
    """(label, twin model maker(solref), designs, reference groups)."""
    lay = layout()
    lay_twin = TwinModel(lay.xml(), "friction_layout")
    lay_designs = [lay_twin.design.replace(fric=f) for f in (20.0, 40.0, 80.0)]
    lay_groups = [dataclasses.replace(lay, links=layout(f).links).group() for f in (20.0, 40.0, 80.0)]
    sm = load_model("washer2d_sidemotor")
    sm_designs = [sm.design, sm.design.replace(fric=20.0, k_r=8000.0), sm.design.replace(fric=80.0, cw=3.0)]
    sm_groups = [sidemotor_group(d, sm.machine) for d in sm_designs]
    sm_xml = (models_dir() / "washer2d_sidemotor.xml").read_text()

    def lay_model(tc):
        return TwinModel(layout(solref=tc).xml(), "friction_layout")

    def sm_model(tc):
        return TwinModel(sm_xml.replace('solreffriction="0.002 1"', f'solreffriction="{tc!r} 1"'), "sidemotor")

    return [("layout", lay_model, lay_designs, lay_groups, lay_twin.machine),
            ("sidemotor", sm_model, sm_designs, sm_groups, sm.machine)]


def time_settings(out: Path, repeats: int = 3) -> None:
    """ms per design of each setting the study found within 3 %, measured in turns so that every
    setting sees the same load (the study's own timings run one after the other)."""
    study = json.loads(out.read_text())
    ok = [g for g in study["grid"] if g["worst_error_pct"] <= TOLERANCE_PCT and g["margin_error_pct"] <= TOLERANCE_PCT]
    label, make, designs, _, machine = cases()[1]
    profile = SpinProfile()
    times: dict[tuple, list[float]] = {}
    for _ in range(repeats):
        for g in ok:
            twin = make(g["solref_s"])
            opts = SimOptions(timestep_s=g["dt_s"], integrator=g["integrator"], check_step="never")
            t0 = time.perf_counter()
            evaluate(twin, designs * 3, machine, profile, options=opts)
            times.setdefault((g["integrator"], g["dt_s"], g["solref_s"]), []).append(
                (time.perf_counter() - t0) / (3 * len(designs)) * 1e3)
    print(f"| integrator | dt (ms) | solreffriction (s) | worst error (%) | ms per design ({label}, median of "
          f"{repeats}) |\n|---|---|---|---|---|")
    for g in ok:
        key = (g["integrator"], g["dt_s"], g["solref_s"])
        print(f"| {key[0]} | {key[1] * 1e3:g} | {key[2]:g} | {g['worst_error_pct']:.2f} | {np.median(times[key]):.0f} |")
    best = min(ok, key=lambda g: np.median(times[(g["integrator"], g["dt_s"], g["solref_s"])]))
    print(f"\ncheapest within {TOLERANCE_PCT:g} %: {best['integrator']} at dt = {best['dt_s']:g} s, solreffriction "
          f"{best['solref_s']:g} s")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="recordings/friction_convergence.json")
    ap.add_argument("--quick", action="store_true",
                    help="the shipped setting alone, one design, a 1 s spin-up (seconds, for the tests)")
    ap.add_argument("--time", action="store_true",
                    help="only time the settings within 3 % (from --out's earlier run): washer2d_sidemotor's "
                         "designs, the settings alternated three times on the same machine load")
    args = ap.parse_args(argv)
    if args.time:
        return time_settings(Path(args.out))
    profile, windows = QUICK_RUN if args.quick else (SpinProfile(), None)
    grid = [SHIPPED] if args.quick else GRID
    out = {"v_eps": V_EPS, "reference": [], "grid": []}
    refs = []
    print("reference convergence (v_eps 1e-4 against 3e-5), worst relative difference:")
    rtol = 1e-5 if args.quick else 1e-8
    for label, make, designs, groups, machine in cases()[:1 if args.quick else None]:
        if args.quick:
            designs, groups = designs[:1], groups[:1]
        r = [reference_metrics(d, machine, profile, windows, group=g, v_eps=V_EPS, rtol=rtol, atol=rtol * 1e-3)
             for d, g in zip(designs, groups)]
        r4 = [reference_metrics(d, machine, profile, windows, group=g, v_eps=1e-4, rtol=rtol, atol=rtol * 1e-3)
              for d, g in zip(designs, groups)]
        conv = max(abs(getattr(a, k) - getattr(b, k)) / abs(getattr(a, k)) * 100 for a, b in zip(r, r4) for k in KEYS)
        print(f"  {label}: {conv:.3f} %", flush=True)
        out["reference"].append({"model": label, "v_eps_1e-4_vs_3e-5_pct": conv})
        refs.append((label, make, designs, r, machine))
    print("\n| integrator | dt (ms) | solreffriction (s) | worst error (%) | worst measure | margin error (% of M g fc) "
          "| ms per design |")
    print("|---|---|---|---|---|---|---|")
    for integrator, dt, tc in grid:
        worst, where, margin, seconds, n = 0.0, "", 0.0, 0.0, 0
        for label, make, designs, ref, machine in refs:
            twin = make(tc)
            opts = SimOptions(timestep_s=dt, integrator=integrator, check_step="never")
            t0 = time.perf_counter()
            got = evaluate(twin, designs, machine, profile, windows, options=opts)
            seconds += time.perf_counter() - t0
            n += len(designs)
            mgf = machine.machine_mass_kg * GRAVITY * machine.friction
            for g, r in zip(got, ref):
                if g.status != "ok":
                    worst, where = np.inf, f"{label}: {g.status}"
                    continue
                margin = max(margin, abs(g.stepping_margin_N - r.stepping_margin_N) / mgf * 100)
                for k in KEYS:
                    e = abs(getattr(g, k) - getattr(r, k)) / abs(getattr(r, k)) * 100
                    if e > worst:
                        worst, where = e, f"{label} {k}"
        ms = seconds / n * 1e3
        out["grid"].append(dict(integrator=integrator, dt_s=dt, solref_s=tc, worst_error_pct=worst,
                                worst_measure=where, margin_error_pct=margin, ms_per_design=ms))
        print(f"| {integrator} | {dt * 1e3:g} | {tc:g} | {worst:.2f} | {where} | {margin:.2f} | {ms:.0f} |", flush=True)
    ok = [g for g in out["grid"] if g["worst_error_pct"] <= TOLERANCE_PCT and g["margin_error_pct"] <= TOLERANCE_PCT]
    if ok:
        best = min(ok, key=lambda g: g["ms_per_design"])
        print(f"\ncheapest within {TOLERANCE_PCT:g} %: {best['integrator']} at dt = {best['dt_s']:g} s, "
              f"solreffriction {best['solref_s']:g} s: worst {best['worst_error_pct']:.2f} %, "
              f"{best['ms_per_design']:.0f} ms per design")
        out["chosen"] = best
    else:
        print(f"\nno setting within {TOLERANCE_PCT:g} %")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
