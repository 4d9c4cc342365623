"""twin cycle: the spin cycle's controller on the twin (plateau, estimate, decision, spin), for one load
or a population of loads, under one policy or the three side by side."""

from __future__ import annotations

import math
import sys

from twin.cli import common
from twin.core.errors import InputError

POLICIES = ("estimate", "oracle", "fixed", "all")


def add_parser(sub):
    from twin.studies.policy import Laundry, Policy

    pol, lau = Policy(), Laundry()
    p = sub.add_parser("cycle", description="Run the spin cycle on the twin: the drive's plateau and ramp, the "
                                            "unbalance estimated from its speed and torque, the policy's decision "
                                            "(the highest safe top speed from the envelope, or redistribute and "
                                            "measure again), and the spin, for one load or a population of loads "
                                            "drawn from a laundry model. Prints whether each spin walked, lifted a "
                                            "foot or struck the cabinet, the mean top speed and the time spent "
                                            "redistributing.")
    common.add_model_args(p)
    g = p.add_argument_group("load (default: one load, the machine's own unbalance)")
    g.add_argument("--unbalance", type=float, default=None, metavar="KG", help="the load's unbalance mass in kg")
    g.add_argument("--angle", type=float, default=None, metavar="DEG", help="its angle at the start, degrees from +x "
                                                                             "towards +z")
    g.add_argument("--offset", type=float, default=None, metavar="M",
                   help="its axial offset in m, towards the rear (3D models)")
    g.add_argument("--loads", type=int, default=None, metavar="N", help="a population of N loads drawn from the "
                                                                          "laundry model instead")
    g.add_argument("--seed", type=int, default=0, help="the laundry's and the drive noise's seed (default 0)")
    g = p.add_argument_group("laundry model (the population, and what a redistribution draws: uniform)")
    g.add_argument("--laundry-min", type=float, default=lau.min_kg, help="lightest unbalance in kg (default %(default)s)")
    g.add_argument("--laundry-max", type=float, default=lau.max_kg, help="heaviest unbalance in kg (default %(default)s)")
    g.add_argument("--laundry-offset", type=float, default=lau.offset_m,
                   help="axial offsets within +-this, m (default %(default)s; 3D models)")
    g = p.add_argument_group("policy")
    g.add_argument("--policy", default="estimate", choices=POLICIES,
                   help="estimate: the envelope read with the drive's estimate (default); oracle: with the true "
                        "unbalance; fixed: every load at --fixed-rpm; all: the three side by side")
    g.add_argument("--margin", type=float, default=pol.margin, help="the estimate read up by this fraction "
                                                                    "(default %(default)s)")
    g.add_argument("--k-sigma", type=float, default=pol.k_sigma,
                   help="and by this many standard deviations (default %(default)s)")
    g.add_argument("--min-rpm", type=float, default=pol.min_rpm,
                   help="a lower safe top speed is redistributed (default %(default)s)")
    g.add_argument("--tries", type=int, default=pol.tries, help="redistributions at most (default %(default)s)")
    g.add_argument("--fixed-rpm", type=float, default=pol.fixed_rpm, help="the fixed policy's top speed (default "
                                                                          "%(default)s)")
    g.add_argument("--plateau-rpm", type=float, default=90.0, help="the measurement's plateau (default %(default)s)")
    g.add_argument("--envelope", metavar="FILE.json",
                   help="the safe map from `twin envelope --json` of this design and machine (default: computed "
                        "here, unbalance 0.1 to 2 kg by 0.1 x 400 to 1400 rpm by 100, at the laundry's axial "
                        "offsets 0 and +-its offset)")
    g.add_argument("--safe-angles", type=int, default=1, metavar="N",
                   help="the computed safe map holds at N starting angles of the unbalance, evenly spaced from the "
                        "machine's (default 1: its own; the drive cannot see the angle the load falls at)")
    g.add_argument("--threads", type=int, default=None, help="rollout threads (default: all cores)")
    g = p.add_argument_group("output")
    common.add_output_args(g, json="write every load's cycle and each policy's summary as JSON",
                           record="write a rerun recording of the cycle (one load only)",
                           spawn="with --record: open it in the rerun viewer")
    g.add_argument("--csv", help="write one row per load and policy as CSV")
    p.set_defaults(run=run)


def _loads(args, machine):
    from twin.studies.policy import Laundry, Load

    laundry = Laundry(args.laundry_min, args.laundry_max, args.laundry_offset)
    one = [o for o, v in (("--unbalance", args.unbalance), ("--angle", args.angle), ("--offset", args.offset))
           if v is not None]
    if args.loads is not None:
        if one:
            raise InputError(f"{' and '.join(one)} set one load; --loads N draws a population: give one or the other")
        if args.loads < 1:
            raise InputError(f"--loads must be >= 1, got {args.loads}")
        return laundry.population(args.loads, args.seed), laundry
    mass = machine.unbalance_mass_kg if args.unbalance is None else args.unbalance
    if not (math.isfinite(mass) and mass > 0):
        raise InputError(f"--unbalance must be > 0 kg, got {mass:g}")
    angle = machine.unbalance_angle_rad if args.angle is None else math.radians(args.angle)
    offset = machine.unbalance_offset_m if args.offset is None else args.offset
    return [Load(mass, angle, offset)], laundry


def format_cycle(c) -> str:
    lines = []
    for k, m in enumerate(c.measured):
        if m.estimate is None:
            lines.append(f"  try {k}: load {m.load.mass_kg:.3f} kg; record refused ({m.refused})")
            continue
        e = m.estimate
        lines.append(f"  try {k}: load {m.load.mass_kg:.3f} kg at {math.degrees(m.load.angle_rad):.0f} deg; estimate "
                     f"{e.unbalance_kg:.4f} +- {e.unbalance_kg_sigma:.4f} kg"
                     + (f", inertia {e.inertia_kg_m2:.4f} kg m^2" if e.inertia_kg_m2 is not None else ""))
    top = f"spin to {c.top_rpm:.0f} rpm" if c.top_rpm > 0 else "no safe speed: no spin"
    lines.append(f"  decision after {c.redistributions} redistribution(s) ({c.time_redistributing_s:.0f} s): {top}")
    if c.spin is not None:
        lines.append(f"  spin: load {c.final.mass_kg:.3f} kg, " + (", ".join(c.spin.problems) or "safe: it did not walk, "
                                                                  "lift a foot or strike the cabinet"))
    return "\n".join(lines)


def format_summary(name: str, s: dict) -> str:
    return (f"{name:<9} {s['loads']} loads: {s['walked']} walked, {s['lifted']} lifted a foot, {s['struck']} struck the "
            f"cabinet, {s['no_spin']} not spun; mean top speed {s['mean_top_rpm']:.0f} rpm; {s['redistributions']} "
            f"redistributions, {s['mean_time_redistributing_s']:.1f} s each load on average")


CSV_COLUMNS = ("policy", "load", "unbalance_kg", "angle_deg", "offset_m", "spun_kg", "estimate_kg", "estimate_sigma_kg",
               "top_rpm", "redistributions", "walked", "lifted", "struck", "problems")


def cycles_csv(pops) -> str:
    """One row per load and policy (CSV_COLUMNS)."""
    import csv
    import io

    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for kind, pop in pops.items():
        for i, c in enumerate(pop.cycles):
            est = c.measured[-1].estimate if c.measured else None
            s = c.spin
            w.writerow([kind, i, f"{c.first.mass_kg:.6g}", f"{math.degrees(c.first.angle_rad):.6g}",
                        f"{c.first.offset_m:.6g}", f"{c.final.mass_kg:.6g}",
                        f"{est.unbalance_kg:.6g}" if est else "", f"{est.unbalance_kg_sigma:.6g}" if est else "",
                        f"{c.top_rpm:g}", c.redistributions, int(bool(s and s.walked)), int(bool(s and s.lifted)),
                        int(bool(s and s.struck)), " ".join(s.problems) if s else "no spin"])
    return out.getvalue()


def run(args) -> int:
    from twin.core.output import atomic_write_text, write_json
    from twin.sim.simulation import SimOptions
    from twin.studies.cycle import Plant, load_envelope, run_cycles
    from twin.studies.policy import Policy

    common.check_outputs(args, (args.csv, "--csv"))
    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads must be >= 1, got {args.threads}")
    if args.safe_angles < 1:
        raise InputError(f"--safe-angles must be >= 1, got {args.safe_angles}")
    if args.envelope and args.safe_angles != 1:
        raise InputError("--safe-angles shapes the safe map computed here; an --envelope file holds its own")
    twin, design, machine = common.model_design_machine(args)
    loads, laundry = _loads(args, machine)
    if args.record and len(loads) > 1:
        raise InputError("--record draws one load's cycle: give --unbalance (and --angle, --offset), not --loads")
    if args.record and args.policy == "all":
        raise InputError("--record draws one policy's cycle: give --policy estimate, oracle or fixed")
    base = Policy(margin=args.margin, k_sigma=args.k_sigma, min_rpm=args.min_rpm, tries=args.tries,
                  fixed_rpm=args.fixed_rpm)
    kinds = ("fixed", "oracle", "estimate") if args.policy == "all" else (args.policy,)
    options = SimOptions(nthread=args.threads)
    safe = spin = clearance = None
    if args.envelope:
        safe, spin, clearance = load_envelope(args.envelope, design, machine)
    plant = Plant(twin, design, machine, spin_profile=spin, plateau_rpm=args.plateau_rpm, options=options, safe=safe,
                  clearance_mm=clearance)
    if safe is None and kinds != ("fixed",):
        offsets = (0.0,) if laundry.offset_m == 0 else (-laundry.offset_m, 0.0, laundry.offset_m)
        print("computing the safe map (twin envelope on the default grid; give --envelope FILE.json to reuse one)",
              file=sys.stderr)
        angles = [machine.unbalance_angle_rad + 2 * math.pi * k / args.safe_angles for k in range(args.safe_angles)]
        plant.safe_map(offsets_m=offsets, angles_rad=angles)
    pops = {k: run_cycles(plant, base.replace(kind=k), loads, laundry, args.seed) for k in kinds}
    if args.record:
        from twin.recording.cycle import record_cycle
        from twin.recording.files import written

        record_cycle(args.record, pops[kinds[0]].cycles[0], plant, spawn=args.spawn)
        print(written(args.record), file=sys.stderr)
    if args.json:
        write_json(args.json, {"model": twin.where, "design": design.as_dict(), "machine": machine.as_dict(),
                               "laundry": {"min_kg": laundry.min_kg, "max_kg": laundry.max_kg,
                                           "offset_m": laundry.offset_m},
                               "plateau_rpm": args.plateau_rpm, "seed": args.seed,
                               "policies": {k: pop.as_dict() for k, pop in pops.items()}})
    if args.csv:
        atomic_write_text(args.csv, cycles_csv(pops))
    if len(loads) == 1:
        for k, pop in pops.items():
            print(f"{k}:")
            print(format_cycle(pop.cycles[0]))
    for k, pop in pops.items():
        print(format_summary(k, pop.summary()))
    return 0
