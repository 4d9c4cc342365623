"""twin validate: the twin driven by the spin profile estimated from a record, beside the measurement."""

from __future__ import annotations

import csv
import io

from twin.cli import common
from twin.cli.estimate import add_record_args, estimate_from_args, format_summary, write_recording
from twin.core.metrics import LABELS
from twin.core.output import atomic_write_text, write_json
from twin.core.profiles import RPM


def add_parser(sub):
    p = sub.add_parser("validate", help="compare the twin with an accelerometer record (the paper's Table 2)",
                       description="Estimate a record, simulate the twin driven by the spin profile estimated "
                                   "from it, put the twin's accelerometer through the same chain and windows, and "
                                   "print twin, measurement and absolute error of each Table-2 measure, with the "
                                   "twin's exact (unfiltered) measures beside them.")
    add_record_args(p)
    common.add_model_args(p)
    common.add_integration_args(p)
    g = p.add_argument_group("output")
    common.add_output_args(g, json="write the measurement, the estimated profile, the twin's metrics and the table")
    g.add_argument("--csv", help="write the table (measure, twin, measurement, abs_error) as CSV")
    common.add_output_args(g, record="write a rerun recording: the estimate beside the twin through the same chain "
                                     "and the twin's exact motion")
    p.set_defaults(run=run)


def format_table(v) -> str:
    head = f"  {'':<26} {'twin':>10} {'measurement':>12} {'abs. error':>11} {'twin (true)':>12}"
    dt = v.trajectory.t[1] - v.trajectory.t[0]
    lines = [format_summary(v.estimate),
             f"twin    {v.trajectory.status}" + (f" ({v.trajectory.message})" if v.trajectory.message else "")
             + f", driven by the estimated speed ({len(v.profile.times_s)} points), simulated at {1e3 * dt:.4g} ms; "
               f"its accelerometer put through the same chain and windows (twin); its exact measures: twin (true)",
             "", head]
    for k, a, b, e, c in v.rows:
        label = "steady spin (rpm)" if k == "rpm_steady" else LABELS[k]
        lines.append(f"  {label:<26} {a:10.4f} {b:12.4f} {e:11.4f} {c:12.4f}")
    return "\n".join(lines)


def table_csv(v) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["measure", "twin", "measurement", "abs_error", "twin_true"])
    for row in v.rows:
        w.writerow([row[0], *(f"{x:.9g}" for x in row[1:])])
    return buf.getvalue()


def run(args) -> int:
    from twin.measurement.validate import validate_estimate

    twin, design, machine = common.model_design_machine(args)
    options = common.sim_options(args)
    common.check_outputs(args, (args.csv, "--csv"))
    v = validate_estimate(estimate_from_args(args), twin, design, machine, options)
    if args.record:  # the twin through the same chain (what the table compares), and its exact motion
        tr, te = v.trajectory, v.twin_estimate
        refs = {} if te is None else {"twin through the chain": {"t": te.t, "x": te.x_m, "z": te.z_m, "rpm": te.rpm}}
        refs["twin exact"] = {"t": tr.t + v.estimate.t[0], "x": tr.x, "z": tr.z, "rpm": tr.spin / RPM}
        write_recording(args.record, v.estimate, references=refs)
    if args.csv:
        atomic_write_text(args.csv, table_csv(v))
    if args.json:
        write_json(args.json, v.as_dict())
    print(format_table(v))
    return 0 if v.ok else 3
