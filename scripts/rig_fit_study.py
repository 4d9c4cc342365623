"""Does gravity or damper friction explain the rig? The rig calibration (the paper's Table 2, docs/paper.md) redone on
the shipped geometry with gravity on, and with friction dampers whose friction is fitted too.

    python scripts/rig_fit_study.py [--starts 6] [--out recordings/rig_fit_study.json] [--quick]

The rig's steady amplitudes are x 5.8 mm and z 5.1 mm; the planar model without gravity cannot make
x larger than z (the z mode is stiffer), so today's rig fit leaves x at -8 % and z at +6 %.
Variants (each fits group mass, unbalance mass and initial angle to all six Table-2 entries):
  1. washer2d, gravity off (the shipped models/rig.json fit; re-fitted here for like with like);
  2. washer2d, gravity on: the springs' preload adds a transverse stiffness T/l;
  3. washer2d with friction dampers (damper frictionloss fitted from 5, 40 and 150 N, the best
     kept; viscous c kept), gravity off;
  4. the same, gravity on.
Friction runs use the friction models' validated integration (RK4, 0.5 ms, solreffriction
2 ms: scripts/friction_convergence.py). Prints one table (fitted values, every relative residual,
the cost) and writes the fits as JSON. --quick: variants 1 and 3 from the shipped rig machine alone (no
scan), 2 residual evaluations each, on a 3 s spin-up (seconds, for the tests; the fits are not the study's).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from twin import SimOptions, SpinProfile, TwinModel, Windows, load_model
from twin.studies import calibrate as cal
from twin.core.design import PRESETS, Design
from twin.core.machine import Machine
from twin.model.twin_model import default_model_path, models_dir

FRICTION_START_N = 10.0
FRICTION_STARTS_N = (5.0, 40.0, 150.0)  # the fit's friction starts (it has basins; the best is kept)


def friction_variant() -> TwinModel:
    """washer2d with friction dampers: damper frictionloss as a seventh variable, fric."""
    xml = default_model_path().read_text()
    xml = xml.replace('<text name="twin:variables" data="k c xs zs xd zd"/>',
                      '<text name="twin:variables" data="k c xs zs xd zd fric"/>\n'
                      '    <text name="twin:var:fric" data="damper1.frictionloss damper2.frictionloss"/>\n'
                      '    <numeric name="twin:bounds:fric" data="0.5 400"/>')
    for d in ("damper1", "damper2"):
        xml = xml.replace(f'<spatial name="{d}" stiffness="0" damping="308.6"',
                          f'<spatial name="{d}" stiffness="0" damping="308.6" frictionloss="{FRICTION_START_N!r}" '
                          f'solreffriction="0.002 1"')
    xml = xml.replace('timestep="0.005" integrator="RK4"', 'timestep="0.0005" integrator="RK4"')
    return TwinModel(xml, "washer2d + friction dampers")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=6)
    ap.add_argument("--out", default="recordings/rig_fit_study.json")
    ap.add_argument("--quick", action="store_true", help="two variants, one start, a 3 s spin-up (the tests)")
    args = ap.parse_args(argv)
    run = dict(profile=None, windows=None, max_nfev=60)
    if args.quick:
        run = dict(profile=SpinProfile(duration_s=3.0, tau_s=0.3), windows=Windows(transient=(0.0, 1.5), steady=(2.0, 3.0)),
                   max_nfev=2)
    target = cal.load_target("rig")
    plain = load_model()
    rig = Machine.load(models_dir() / "rig.json", base=plain.machine)
    fric = friction_variant()
    fric_design = fric.check_design(Design({**PRESETS["paper"].as_dict(), "fric": FRICTION_START_N}))
    variants = [
        ("washer2d, gravity off", plain, PRESETS["paper"], SimOptions(gravity=False), ()),
        ("washer2d, gravity on", plain, PRESETS["paper"], SimOptions(gravity=True), ()),
        ("friction dampers, gravity off", fric, fric_design, SimOptions(gravity=False), ("fric",)),
        ("friction dampers, gravity on", fric, fric_design, SimOptions(gravity=True), ("fric",)),
    ]
    if args.quick:  # the shipped rig machine as the one start: no scan
        variants = variants[::2]
        args.starts = [{k: getattr(rig, k) for k in ("group_mass_kg", "unbalance_mass_kg", "unbalance_angle_rad")}]
    rows = []
    for label, twin, design, options, fit_design in variants:
        print(f"fitting: {label} ...", file=sys.stderr, flush=True)
        frictions = FRICTION_STARTS_N[1:2] if args.quick else FRICTION_STARTS_N
        starts = [design.replace(fric=f) for f in frictions] if fit_design else [design]
        counts = [args.starts if isinstance(args.starts, int) else [s | {k: d[k] for k in fit_design}
                                                                    for s in args.starts] for d in starts]
        fits = [cal.calibrate(twin, target, d, rig, options=options, starts=n, fit_design=fit_design, **run)
                for d, n in zip(starts, counts)]
        fit = min(fits, key=lambda f: f.cost)
        if fit_design:
            print("  friction starts -> fitted, cost: " + "; ".join(
                f"{d['fric']:g} -> {f.design['fric']:.1f} N, {f.cost:.5f}" for d, f in zip(starts, fits)),
                file=sys.stderr, flush=True)
        rows.append((label, fit))
        print(f"  cost {fit.cost:.5f}, residuals " + ", ".join(f"{k} {100 * v:+.1f} %" for k, v in fit.residuals().items())
              + (f", friction {fit.design['fric']:.1f} N" if fit_design else ""), file=sys.stderr, flush=True)
    keys = cal.TABLE2_KEYS
    head = ["variant", "m (kg)", "m_u (kg)", "beta0 (deg)", "friction (N)"] + [cal.TABLE2_LABELS[k] for k in keys] + ["cost"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    out = []
    for label, fit in rows:
        f = fit.fitted()
        res = fit.residuals()
        cells = [label, f"{f['group_mass_kg']:.2f}", f"{f['unbalance_mass_kg']:.4f}", f"{f['unbalance_angle_deg']:.1f}",
                 f"{fit.design['fric']:.1f}" if "fric" in fit.design.names else "-"]
        cells += [f"{100 * res[k]:+.1f} %" for k in keys] + [f"{fit.cost:.5f}"]
        print("| " + " | ".join(cells) + " |")
        out.append({"variant": label, "fitted": f, "design": fit.design.as_dict(), "residuals": res, "cost": fit.cost,
                    "twin_mm": fit.twin_values(), "simulations": fit.simulations})
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
