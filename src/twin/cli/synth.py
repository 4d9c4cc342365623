"""twin synth: a synthetic record of the twin through a sensor model, with ground truth: the tub
accelerometer, the drive's speed and torque, or both in one record."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from twin.cli import common
from twin.core.metrics import LABELS
from twin.core.errors import InputError
from twin.core.metrics import compute_metrics
from twin.core.output import names_stdout, write_csv, write_json


def _bias(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise InputError(f"--bias expects AX,AY,AZ in m/s^2, got {text!r}")
    return tuple(common.number(v, "--bias") for v in parts)


SIGNALS = ("acc", "drive", "both")


def add_parser(sub):
    from twin.measurement.drive import DriveSensor
    from twin.measurement.sensor import SensorModel

    p = sub.add_parser("synth", description="Simulate the twin and read its accelerometer through a sensor model "
                                   "(sample rate, range with clipping, gravity, bias, noise, quantisation), or its "
                                   "drive's speed and torque (Hall-sensor speed, current-sensor noise and "
                                   "quantisation), or both. Writes the record CSV (t,ax,ay,az; t,speed_rpm,torque_Nm; "
                                   "or all of them) and a ground-truth CSV (t,x_mm,z_mm,rpm, and torque_Nm).")
    p.add_argument("record_csv", metavar="RECORD.csv", help="the record to write")
    p.add_argument("--signals", default="acc", choices=SIGNALS,
                   help="acc: the tub accelerometer (default); drive: the drive's speed and torque; both. With the "
                        "drive's signals the run has gravity on (the drive feels the unbalance's weight; --no-gravity "
                        "takes it off) and the profile defaults to the measurement before a spin: a plateau at 90 rpm "
                        "for 8 s, then 2 s of ramp towards 150 rpm (tau 0.5 s)")
    p.add_argument("--truth", help="ground-truth CSV to write (default: RECORD.truth.csv)")
    common.add_model_args(p)
    common.add_profile_args(p)
    p.set_defaults(profile=None)  # accelerometer: updown (the paper's run up, hold, stop); drive: see --signals
    s = SensorModel()
    g = p.add_argument_group("sensor model")
    g.add_argument("--fs", type=float, default=None,
                   help=f"sample rate in Hz of the record (default {s.fs_hz:g}, the accelerometer's; "
                        f"{DriveSensor.fs_hz:g} with --signals drive)")
    g.add_argument("--range", type=float, default=s.range_g, dest="range_g",
                   help="full scale in g, readings clip at +-range (default %(default)s)")
    g.add_argument("--sensor-no-gravity", action="store_true",
                   help="the sensor does not feel gravity: leave it out of az (default: az feels +1 g)")
    g.add_argument("--bias", type=str, default="0,0,0", metavar="AX,AY,AZ", help="DC bias per axis in m/s^2")
    g.add_argument("--noise", type=float, default=s.noise_m_s2,
                   help="white-noise RMS per axis in m/s^2 (default %(default)s)")
    g.add_argument("--bits", type=int, default=s.bits, help="quantisation bits over the range, 0 = none "
                                                            "(default %(default)s)")
    g.add_argument("--seed", type=int, default=s.seed, help="noise seed (default %(default)s)")
    g.add_argument("--units", default="m/s2", choices=("m/s2", "g"), help="units of the written record")
    d = DriveSensor()
    g = p.add_argument_group("drive model (with --signals drive or both; the sample rate is --fs)")
    g.add_argument("--counts-per-rev", type=int, default=d.counts_per_rev,
                   help="speed-sensor edges per drum turn, read edge to edge (default %(default)s)")
    g.add_argument("--speed-resolution", type=float, default=d.speed_resolution_rpm,
                   help="speed reading's resolution in rpm (default %(default)s)")
    g.add_argument("--torque-noise", type=float, default=d.torque_noise_Nm,
                   help="torque reading's white-noise RMS in N m (default %(default)s)")
    g.add_argument("--torque-range", type=float, default=d.torque_range_Nm,
                   help="torque reading's full scale in N m, readings clip at +-range (default %(default)s)")
    g.add_argument("--torque-bits", type=int, default=d.torque_bits,
                   help="torque quantisation bits over the range, 0 = none (default %(default)s)")
    common.add_output_args(p, json="write design, machine, profile, sensor and the true metrics (and the drive's "
                                   "truth: unbalance, its angle, the drum's inertia) as JSON")
    p.set_defaults(run=run)


def truth_path(record_csv: str, truth: str | None) -> Path:
    if truth:
        return Path(truth)
    p = Path(record_csv)
    return p.with_name(p.stem + ".truth" + (p.suffix or ".csv"))


def _drive_profile(args):
    """The drive's profile and the truth's windows: the measurement before a spin unless the command
    line shapes a profile (a ramp by default); the windows need not lie at a steady speed."""
    from twin.core.metrics import Windows
    from twin.measurement.drive import measurement_profile

    shaped = [v for v in (args.rpm, args.tau, args.duration, args.down_at, args.plateau_rpm, args.plateau_s)
              if v is not None]
    if args.profile is None and not shaped:
        profile = measurement_profile()
    else:
        profile = common.profile_from_args(_with(args, profile=args.profile or "ramp"))
    default = Windows.for_profile(profile)
    windows = Windows(transient=tuple(args.transient or default.transient), steady=tuple(args.steady or default.steady))
    windows.check(profile, require_steady=False)
    return profile, windows


def _with(args, **changes):
    import argparse

    return argparse.Namespace(**{**vars(args), **changes})


def run(args) -> int:
    from twin.measurement.drive import DriveSensor
    from twin.measurement.sensor import SensorModel

    twin, design, machine = common.model_design_machine(args)
    drive = args.signals in ("drive", "both")
    if drive:
        profile, windows = _drive_profile(args)
        options = common.sim_options(args)
    else:
        profile, windows, options = common.profile_windows_options(_with(args, profile=args.profile or "updown"))
    fs = args.fs if args.fs is not None else (DriveSensor.fs_hz if args.signals == "drive" else SensorModel.fs_hz)
    sensor = SensorModel(fs_hz=fs, range_g=args.range_g, gravity=not args.sensor_no_gravity, bias_m_s2=_bias(args.bias),
                         noise_m_s2=args.noise, bits=args.bits, seed=args.seed)
    drive_sensor = DriveSensor(fs_hz=fs, counts_per_rev=args.counts_per_rev,
                               speed_resolution_rpm=args.speed_resolution, torque_noise_Nm=args.torque_noise,
                               torque_range_Nm=args.torque_range, torque_bits=args.torque_bits,
                               seed=args.seed) if drive else None
    if names_stdout(args.record_csv) and not args.truth:
        raise InputError("the record goes to standard output: give --truth PATH for the ground truth")
    truth = truth_path(args.record_csv, args.truth)
    if Path(args.record_csv).resolve() == truth.resolve():
        raise InputError("--truth must differ from the record path")
    common.check_outputs(args, (args.record_csv, "record"), (truth, "--truth"))
    if drive:
        return _run_drive(args, twin, design, machine, profile, windows, options, sensor, drive_sensor, truth)
    return _run_acc(args, twin, design, machine, profile, windows, options, sensor, truth)


def _run_drive(args, twin, design, machine, profile, windows, options, sensor, drive_sensor, truth) -> int:
    import dataclasses

    from twin.measurement.drive import synthesize_drive
    from twin.measurement.record import STANDARD_G

    if options.gravity is None:
        options = dataclasses.replace(options, gravity=True)
    acc = sensor if args.signals == "both" else None
    syn = synthesize_drive(twin, design, machine, profile, drive_sensor, options, accelerometer=acc)
    traj = syn.trajectory
    if not syn.ok:
        print(f"simulation diverged ({traj.message}); nothing written", file=sys.stderr)
        return 3
    rec = syn.record
    columns = {"t": rec.t}
    if acc is not None:
        scale = 1.0 / STANDARD_G if args.units == "g" else 1.0
        columns |= {"ax": syn.acc[:, 0] * scale, "ay": syn.acc[:, 1] * scale, "az": syn.acc[:, 2] * scale}
    columns |= {"speed_rpm": rec.speed_rpm, "torque_Nm": rec.torque_Nm}
    idx = syn.samples
    write_csv(args.record_csv, columns, fmt="%.10g")
    write_csv(truth, {"t": rec.t, "x_mm": 1e3 * traj.x[idx], "z_mm": 1e3 * traj.z[idx], "rpm": syn.rpm,
                      "torque_Nm": syn.torque_Nm}, fmt="%.10g")
    metrics = compute_metrics(traj, windows)
    if args.json:
        write_json(args.json, {"design": design.as_dict(), "machine": machine.as_dict(), "profile": profile.as_dict(),
                               "signals": args.signals, "drive_sensor": drive_sensor.as_dict(),
                               **({"sensor": sensor.as_dict(), "units": args.units} if acc is not None else {}),
                               "simulation_step_s": traj.dt, "gravity": bool(options.gravity),
                               "clipped_torque_samples": syn.clipped, "drive_truth": syn.truth,
                               "windows": windows.as_dict(), "truth_metrics": metrics.as_dict(),
                               "record": str(args.record_csv), "truth": str(truth)})
    if syn.clipped:
        print(f"warning: {syn.clipped} torque readings clipped at +-{drive_sensor.torque_range_Nm:g} N m", file=sys.stderr)
    print(f"record  {args.record_csv}  {rec.t.size} samples at {drive_sensor.fs_hz:g} Hz ({rec.duration_s:.3f} s), "
          f"{', '.join(columns)}; simulated at {1e3 * traj.dt:.4g} ms, gravity {'on' if options.gravity else 'off'}")
    print(f"truth   {truth}  (t, x_mm, z_mm, rpm, torque_Nm)")
    print(f"drive   {drive_sensor.counts_per_rev} edges per turn read edge to edge, speed resolution "
          f"{drive_sensor.speed_resolution_rpm:g} rpm; torque noise {drive_sensor.torque_noise_Nm:g} N m RMS, range "
          f"+-{drive_sensor.torque_range_Nm:g} N m, {drive_sensor.torque_bits or 'no'} bits, seed {drive_sensor.seed}; "
          f"{syn.clipped} clipped")
    tr_ = syn.truth
    print(f"true unbalance {tr_['unbalance_kg_m']:.5f} kg m ({tr_['unbalance_kg']:.4g} kg at r = {tr_['radius_m']:g} m, "
          f"at {np.degrees(tr_['unbalance_angle_rad']):.1f} deg), drum inertia with its load "
          f"{tr_['inertia_kg_m2']:.5f} kg m^2; true spin max {np.max(syn.rpm):.1f} rpm")
    return 0


def _run_acc(args, twin, design, machine, profile, windows, options, sensor, truth) -> int:
    from twin.measurement.record import STANDARD_G
    from twin.measurement.sensor import synthesize

    syn = synthesize(twin, design, machine, profile, sensor, options)
    traj = syn.trajectory
    if not syn.ok:
        print(f"simulation diverged ({traj.message}); nothing written", file=sys.stderr)
        return 3
    rec = syn.record
    scale = 1.0 / STANDARD_G if args.units == "g" else 1.0
    write_csv(args.record_csv, {"t": rec.t, "ax": rec.acc[:, 0] * scale, "ay": rec.acc[:, 1] * scale,
                                "az": rec.acc[:, 2] * scale}, fmt="%.10g")
    write_csv(truth, {"t": rec.t, "x_mm": 1e3 * syn.x_m, "z_mm": 1e3 * syn.z_m, "rpm": syn.rpm}, fmt="%.10g")
    metrics = compute_metrics(traj, windows)
    if args.json:
        write_json(args.json, {"design": design.as_dict(), "machine": machine.as_dict(),
                               "profile": profile.as_dict(), "sensor": sensor.as_dict(), "units": args.units,
                               "simulation_step_s": float(traj.t[1] - traj.t[0]), "clipped_samples": syn.clipped,
                               "windows": windows.as_dict(), "truth_metrics": metrics.as_dict(),
                               "record": str(args.record_csv), "truth": str(truth)})
    if syn.clipped:
        print(f"warning: {syn.clipped} readings clipped at +-{sensor.range_g:g} g", file=sys.stderr)
    print(f"record  {args.record_csv}  {rec.t.size} samples at {sensor.fs_hz:g} Hz ({rec.duration_s:.3f} s), "
          f"units {args.units}, simulated at {1e3 * (traj.t[1] - traj.t[0]):.4g} ms")
    print(f"truth   {truth}  (t, x_mm, z_mm, rpm)")
    print(f"sensor  range +-{sensor.range_g:g} g, gravity {'on az' if sensor.gravity else 'off'}, bias "
          f"{','.join(f'{b:g}' for b in sensor.bias_m_s2)} m/s^2, noise {sensor.noise_m_s2:g} m/s^2 RMS, "
          f"{sensor.bits or 'no'} bits, seed {sensor.seed}; {syn.clipped} clipped")
    print(f"true spin max {np.max(syn.rpm):.1f} rpm; true measures over transient "
          f"{windows.transient[0]:g}:{windows.transient[1]:g} s, steady {windows.steady[0]:g}:{windows.steady[1]:g} s:")
    for k in ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm"):
        print(f"  {LABELS[k]:<26} {getattr(metrics, k):10.4f}")
    return 0
