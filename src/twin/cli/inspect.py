"""twin inspect: check a model against the MJCF contract and say what it holds."""

from __future__ import annotations

import sys

from twin.cli import common
from twin.core.output import write_json


def add_parser(sub):
    p = sub.add_parser("inspect", description="Validate an MJCF model against twin's contract; list its parts, masses, "
                                   "design variables, sensors and modes, or every problem found.")
    p.add_argument("model", nargs="?", default=None, help="MJCF file or shipped model name (default: washer2d)")
    common.add_output_args(p, json="write the report as JSON")
    p.set_defaults(run=run)


def run(args) -> int:
    from twin.studies.inspection import inspect_model

    common.check_outputs(args)
    report = inspect_model(args.model)
    if args.json:
        write_json(args.json, {"model": report.path, "ok": report.ok, "problems": report.problems} | report.facts)
    print(report.text(), file=sys.stdout if report.ok else sys.stderr)
    return 0 if report.ok else 2
