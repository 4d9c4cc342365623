"""twin unbalance: the unbalance and the load's inertia from a drive record (speed and torque)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from twin.cli import common
from twin.core.errors import InputError


def add_parser(sub):
    from twin.measurement.drive import DriveSensor

    p = sub.add_parser("unbalance", description="Estimate the unbalance (kg m, and kg at the drum radius) and the "
                                                "drum's spin inertia with its load from a drive record: the torque's "
                                                "once-per-turn ripple on a constant-speed plateau (the unbalance's "
                                                "weight) and the torque on the ramp after it, with the suspension's "
                                                "bias corrected by running the same measurement on the twin of the "
                                                "named model and machine.")
    p.add_argument("record_csv", metavar="RECORD.csv",
                   help="drive record: header t,speed_rpm,torque_Nm (s, rpm, N m), optionally ax,az (the tub "
                        "accelerometer, m/s^2): a plateau above the sticking speed, then a ramp")
    common.add_model_args(p)
    g = p.add_argument_group("drive")
    g.add_argument("--counts-per-rev", type=int, default=DriveSensor.counts_per_rev,
                   help="the drive's speed-sensor edges per drum turn, read edge to edge, for the twin's runs of "
                        "the correction (default %(default)s, Hall sensors of a direct drive)")
    g.add_argument("--threads", type=int, default=None, help="rollout threads of the correction runs (default: all "
                                                              "cores)")
    g = p.add_argument_group("output")
    common.add_output_args(g, json="write the estimate (unbalance_kg_m, unbalance_kg, inertia_kg_m2, each with its "
                                   "_sigma), its windows, the fits, the raw values and the bias as JSON",
                           record="write a rerun recording: the plateau's torque with the fitted ripple, the ramp, "
                                  "and the estimate")
    p.set_defaults(run=run)


def format_estimate(est) -> str:
    raw, sp = est.raw, est.raw.spans
    rec = raw.record
    t0 = float(rec.t[0])
    lines = [f"record     {rec.source}  {rec.t.size} samples at {rec.fs_hz:.6g} Hz ({rec.duration_s:.3f} s)"]
    if rec.checks:
        lines.append("checks     " + "; ".join(f"{k}: {v}" for k, v in rec.checks.items()))
    ramp = (f"; ramp {sp.ramp.start_s + t0:.3f}:{sp.ramp.end_s + t0:.3f} s to {raw.ramp_rpm:.1f} rpm"
            if sp.ramp is not None and raw.ramp_rpm is not None else "; no ramp after it (no inertia)")
    lines.append(f"plateau    {sp.plateau.start_s + t0:.3f}:{sp.plateau.end_s + t0:.3f} s at {sp.plateau_rpm:.2f} rpm "
                 f"(the laundry sticks above {est.sticking_rpm:.1f} rpm at r = {est.radius_m:g} m){ramp}")
    lines.append(f"unbalance  {est.unbalance_kg_m:.5f} +- {est.unbalance_kg_m_sigma:.5f} kg m = {est.unbalance_kg:.4f} +- "
                 f"{est.unbalance_kg_sigma:.4f} kg at r = {est.radius_m:g} m, at {math.degrees(est.angle_rad):.1f} deg "
                 f"at the record's start")
    if est.inertia_kg_m2 is not None:
        lines.append(f"inertia    {est.inertia_kg_m2:.5f} +- {est.inertia_kg_m2_sigma:.5f} kg m^2 (the drum with its load)")
    if est.accelerometer is not None:
        lines.append(f"tub acc.   {est.accelerometer[0]:.5f} +- {est.accelerometer[1]:.5f} kg m (the tub's once-per-turn "
                     f"acceleration against the twin's)")
    offset = (f", its inertia {est.inertia_offset_kg_m2:+.5f} kg m^2 off" if est.inertia_offset_kg_m2 is not None else "")
    lines.append(f"bias       on the twin ({Path(est.model).name}) the fit reads the ripple at {est.gain:.4f} of m_u g r{offset}: "
                 f"corrected (raw {raw.unbalance_kg_m:.5f} kg m"
                 + (f", {raw.inertia.inertia_kg_m2:.5f} kg m^2)" if raw.inertia is not None else ")"))
    return "\n".join(lines)


def run(args) -> int:
    from twin.core.output import write_json
    from twin.measurement.drive import DriveSensor
    from twin.measurement.drive_reading import read_drive_record
    from twin.measurement.unbalance import estimate_unbalance
    from twin.sim.simulation import SimOptions

    common.check_outputs(args)
    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads must be >= 1, got {args.threads}")
    twin, design, machine = common.model_design_machine(args)
    sensor = DriveSensor(counts_per_rev=args.counts_per_rev)
    record = read_drive_record(args.record_csv)
    est = estimate_unbalance(record, twin, design, machine, SimOptions(nthread=args.threads), sensor)
    if args.record:
        from twin.recording.cycle import record_unbalance
        from twin.recording.files import written

        record_unbalance(args.record, est)
        print(written(args.record), file=sys.stderr)
    if args.json:
        write_json(args.json, {**est.as_dict(), "model": twin.where, "design": design.as_dict(),
                               "machine": machine.as_dict()})
    print(format_estimate(est))
    return 0
