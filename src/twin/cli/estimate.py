"""twin estimate: displacement, spin speed and the paper's Table-2 measures from an accelerometer CSV."""

from __future__ import annotations

import math
import sys

from twin.cli import common
from twin.core.metrics import LABELS
from twin.core.errors import InputError
from twin.core.output import write_csv, write_json


def add_record_args(p) -> None:
    """The record and the chain's settings (shared with twin validate)."""
    from twin.measurement import signals
    from twin.measurement.record import UNITS

    p.add_argument("record_csv", metavar="RECORD.csv",
                   help="accelerometer record: header t,ax,ay,az (t optional with --fs); ax across the drum "
                        "axis (x), ay along it, az vertical (z)")
    g = p.add_argument_group("record")
    g.add_argument("--fs", type=float, default=None, help="sample rate in Hz (needed when the CSV has no t column)")
    g.add_argument("--units", default="m/s2", choices=sorted(UNITS), help="acceleration units (default m/s2)")
    g.add_argument("--resample", action="store_true",
                   help="interpolate uneven time stamps onto a uniform grid (default: refuse them)")
    g.add_argument("--range", type=float, default=None, dest="range_g", metavar="G",
                   help="the sensor's full scale in g: any sample at it is clipping (default: clipping is found "
                        "from flat tops at the record's extremes)")
    g.add_argument("--despike", action="store_true",
                   help="replace isolated single-sample spikes by their neighbours' cubic prediction and list "
                        "them (default: refuse a record with spikes)")
    g.add_argument("--transient", type=common.window, default=None, metavar="A:B",
                   help="transient window in s of the record's time (default: start to the steady window)")
    g.add_argument("--steady", type=common.window, default=None, metavar="A:B",
                   help="steady window in s (default: the longest span with the speed within 3 %% of its max)")
    c = signals.DisplacementChain()
    f = signals.FrequencyChain()
    g = p.add_argument_group("measurement chain (defaults: the paper's)")
    g.add_argument("--lowpass", type=float, default=c.lowpass_hz, help="low-pass cut-off in Hz (default %(default)s)")
    g.add_argument("--highpass", type=float, default=c.highpass_hz,
                   help="high-pass cut-off in Hz, before and after each integration (default %(default)s)")
    g.add_argument("--order", type=int, default=c.lowpass_order, help="Butterworth order (default %(default)s)")
    g.add_argument("--speed-axis", default="x", choices=("x", "z"),
                   help="acceleration the spin speed is read from (default x)")
    g.add_argument("--min-freq", type=float, default=f.min_hz,
                   help="spin estimates below this frequency in Hz are invalid (default %(default)s)")
    g.add_argument("--smooth", type=float, default=f.smooth_s,
                   help="Savitzky-Golay window of the speed estimate in s (default %(default)s)")


def _positive(v: float, what: str) -> float:
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{what} must be > 0, got {v:g}")
    return v


def estimate_from_args(args):
    """Read the record named on the command line and estimate it with the chain's options."""
    from twin.measurement import signals
    from twin.measurement.estimate import estimate
    from twin.measurement.reading import read_record

    for v, what in ((args.lowpass, "--lowpass"), (args.highpass, "--highpass"), (args.min_freq, "--min-freq"),
                    (args.smooth, "--smooth")):
        _positive(v, what)
    if args.order < 1:
        raise InputError(f"--order must be >= 1, got {args.order}")
    record = read_record(args.record_csv, fs_hz=args.fs, units=args.units, resample=args.resample,
                         range_g=args.range_g, despike=args.despike)
    chain = signals.DisplacementChain(lowpass_hz=args.lowpass, lowpass_order=args.order,
                                      highpass_hz=args.highpass, highpass_order=args.order)
    freq = signals.FrequencyChain(min_hz=args.min_freq, smooth_s=args.smooth)
    return estimate(record, transient=args.transient, steady=args.steady, chain=chain, freq_chain=freq,
                    speed_axis=args.speed_axis)


def add_parser(sub):
    p = sub.add_parser("estimate", description="Run the paper's measurement chain on an accelerometer CSV: displacement "
                                   "(filters + double integration), spin speed (Hilbert instantaneous "
                                   "frequency) and the Table-2 measures.")
    add_record_args(p)
    g = p.add_argument_group("output")
    common.add_output_args(g, json="write record, windows, metrics, spin and chain settings as JSON")
    g.add_argument("--csv", help="write t, x_mm, z_mm, rpm (rpm nan where invalid) as CSV")
    common.add_output_args(g, record="write a rerun recording of the estimate")
    g.add_argument("--truth", metavar="TRUTH.csv",
                   help="with --record: draw this ground truth (t,x_mm,z_mm,rpm, as twin synth writes) beside the "
                        "estimate, with the RMS error of each")
    p.set_defaults(run=run)


def format_summary(est) -> str:
    r, s = est.record, est.spin
    lines = [
        f"record  {r.source}  {r.t.size} samples at {r.fs_hz:.6g} Hz ({r.duration_s:.3f} s)"
        + (f"  [{r.note}]" if r.note else ""),
        f"spin    max {s['rpm_max']:.1f} rpm, steady {s['rpm_steady']:.1f} rpm; valid {s['valid_from_s']:.2f} to "
        f"{s['valid_to_s']:.2f} s ({100 * s['valid_fraction']:.1f} % of samples)",
        f"windows transient {est.transient_s[0]:.3f}:{est.transient_s[1]:.3f} s, steady {est.steady_s[0]:.3f}:"
        f"{est.steady_s[1]:.3f} s" + (" (automatic: speed within 3 % of its max)" if est.steady_auto else ""),
        f"chain   gain at the steady speed {est.chain_gain:.4f} (1 = exact)",
    ]
    if r.checks:
        lines.append("checks  " + "; ".join(f"{k}: {v}" for k, v in r.checks.items() if isinstance(v, str)))
    a, b = est.displacement_s
    if a > r.t[0] + 1e-9 or b < r.t[-1] - 1e-9:
        lines.append(f"note    the record starts or ends with the drum turning: displacement is reliable only "
                     f"within {a:.3f}:{b:.3f} s (x_mm, z_mm nan outside)")
    return "\n".join(lines)


def format_table(est) -> str:
    rows = [f"  {LABELS[k]:<26} {v:10.4f}" for k, v in est.metrics.items()]
    return format_summary(est) + "\n\n" + "\n".join(rows)


def write_recording(path, est, truth=None, references=None) -> None:
    from twin.recording import record_measurement
    from twin.recording.files import written
    record_measurement(path, est.t, est.record.acc, est.acc_filtered, est.x_m, est.z_m, est.rpm, truth=truth,
                       references=references)
    print(written(path), file=sys.stderr)


def run(args) -> int:
    if args.truth and not args.record:
        raise InputError("--truth is drawn into the recording: give --record PATH.rrd too")
    common.check_outputs(args, (args.csv, "--csv"))
    truth = None
    if args.truth:
        from twin.measurement.reading import read_truth
        truth = read_truth(args.truth)
    est = estimate_from_args(args)
    if args.record:  # first: the one output that can still fail after all the work
        write_recording(args.record, est, truth=truth)
    if args.csv:
        write_csv(args.csv, est.columns(), fmt="%.10g")
    if args.json:
        write_json(args.json, est.as_dict())
    print(format_table(est))
    return 0
