"""twin synth: a synthetic accelerometer record of the twin through a sensor model, with ground truth."""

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


def add_parser(sub):
    from twin.measurement.sensor import SensorModel

    p = sub.add_parser("synth", description="Simulate the twin and read its accelerometer through a sensor model "
                                   "(sample rate, range with clipping, gravity, bias, noise, quantisation). "
                                   "Writes the record CSV (t,ax,ay,az) and a ground-truth CSV (t,x_mm,z_mm,rpm).")
    p.add_argument("record_csv", metavar="RECORD.csv", help="the record to write")
    p.add_argument("--truth", help="ground-truth CSV to write (default: RECORD.truth.csv)")
    common.add_model_args(p)
    common.add_profile_args(p)
    p.set_defaults(profile="updown")  # the paper's experiment: run up, hold, stop
    s = SensorModel()
    g = p.add_argument_group("sensor model")
    g.add_argument("--fs", type=float, default=s.fs_hz, help="sample rate in Hz (default %(default)s)")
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
    common.add_output_args(p, json="write design, machine, profile, sensor and the true metrics as JSON")
    p.set_defaults(run=run)


def truth_path(record_csv: str, truth: str | None) -> Path:
    if truth:
        return Path(truth)
    p = Path(record_csv)
    return p.with_name(p.stem + ".truth" + (p.suffix or ".csv"))


def run(args) -> int:
    from twin.measurement.record import STANDARD_G
    from twin.measurement.sensor import SensorModel, synthesize

    twin, design, machine = common.model_design_machine(args)
    profile, windows, options = common.profile_windows_options(args)
    sensor = SensorModel(fs_hz=args.fs, range_g=args.range_g, gravity=not args.sensor_no_gravity, bias_m_s2=_bias(args.bias),
                         noise_m_s2=args.noise, bits=args.bits, seed=args.seed)
    if names_stdout(args.record_csv) and not args.truth:
        raise InputError("the record goes to standard output: give --truth PATH for the ground truth")
    truth = truth_path(args.record_csv, args.truth)
    if Path(args.record_csv).resolve() == truth.resolve():
        raise InputError("--truth must differ from the record path")
    common.check_outputs(args, (args.record_csv, "record"), (truth, "--truth"))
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
