"""The paper's design space, exhaustively: all 8^6 = 262,144 level combinations (docs/paper.md).

Runs `twin sweep --grid paper` through twin.studies.sweep.run_sweep (streamed, resumable: run the same
command again after an interruption), then prints, for f1, f2 and f3, the global optimum over the
feasible designs (stepping check passed, not diverged) next to the paper's Table 5 design for that
criterion (twin.core.design.PRESETS['paper-f1'..'paper-f3']: as printed, and at its grid point) and,
with --ga, next to what `twin optimize --json` found. The tables also go to recordings/paper_grid.md.

    .venv/bin/python scripts/paper_grid.py                      # the full grid: ~25 min of both cores
    .venv/bin/python scripts/paper_grid.py --workers 2          # the same on a local Dask cluster
    .venv/bin/python scripts/paper_grid.py --scheduler tcp://HOST:8786
    .venv/bin/python scripts/paper_grid.py --ga f1.json --ga f2.json --ga f3.json   # compare GA runs
    .venv/bin/python scripts/paper_grid.py --ga recordings/ga_f3.json --ga recordings/ga_default_f3.json
    .venv/bin/python scripts/paper_grid.py --subset 50 --out /tmp/grid.csv          # a quick try
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from twin.core import space as space_mod
from twin.studies import sweep as sweep_mod
from twin.cli import common
from twin.core.design import FIELDS, PRESETS, Design
from twin.core.errors import InputError, TwinError
from twin.core.metrics import feasible
from twin.evaluation.local import evaluate
from twin.core.output import atomic_write_text, check_writable

ROOT = Path(__file__).resolve().parent.parent
CRITERIA = ("f1", "f2", "f3")


def level_indices(designs: np.ndarray) -> np.ndarray:
    """(n, 6) level number (0..7) of each gene: the nearest of twin.core.space.PAPER_LEVELS."""
    designs = np.atleast_2d(designs)
    out = np.empty(designs.shape, dtype=np.int64)
    for j, f in enumerate(FIELDS):
        lv = np.asarray(space_mod.PAPER_LEVELS[f])
        out[:, j] = np.abs(designs[:, j, None] - lv[None, :]).argmin(axis=1)
    return out


def grid_index(levels: np.ndarray) -> np.ndarray:
    """Row of the paper grid (itertools.product order, k slowest) for level numbers (n, 6)."""
    levels = np.atleast_2d(levels)
    return (levels * (8 ** np.arange(5, -1, -1))).sum(axis=1)


def subset_rows(n: int) -> np.ndarray:
    """n evenly spaced grid rows plus the grid points of the original and the Table 5 designs."""
    even = np.linspace(0, 8 ** 6 - 1, n).round().astype(np.int64)
    special = grid_index(level_indices(np.array([PRESETS[p].as_tuple() for p in ("paper", *_table5())])))
    return np.unique(np.concatenate([even, special]))


def _table5() -> tuple[str, ...]:
    return tuple(f"paper-{f}" for f in CRITERIA)


def rank_of(columns: dict, fitness: str, value: float) -> int:
    """1 + the number of feasible grid designs strictly better than value."""
    live = feasible(columns["status"], columns["stepping_ok"])
    return 1 + int(np.sum(columns[fitness][live] > value))


def _design_text(d) -> str:
    return " ".join(f"{f}={v:.6g}" for f, v in zip(FIELDS, d))


def _ga_runs(paths: list[str]) -> dict[str, list[dict]]:
    """fitness -> what each `twin optimize --json` file for it says (best design/fitness, evaluations)."""
    runs = {}
    for p in paths:
        try:
            data = json.loads(Path(p).read_text())
            fit = data["settings"]["fitness"]
            hist = data["history"]
            best = float(data["best"]["fitness"])
            # The design count at the best design's first run, as twin optimize reports it; older files
            # without it: the count at the end of the generation that first held it.
            first = data.get("best_evaluation") or next((h["evaluations"] for h in hist if h["best_fitness"] >= best),
                                                        data["evaluations"])
            s = data["settings"]
            label = ("GA paper mode" if s.get("mode", "paper") == "paper" else
                     "DE" if s.get("method") == "de" else "GA default")
            runs.setdefault(fit, []).append(
                {"path": p, "label": label, "design": Design.from_dict(data["best"]["design"]), "fitness": best,
                 "evaluations": int(data["evaluations"]), "first_reached": int(first),
                 "generations": len(hist) - 1, "termination": data.get("termination")})
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise InputError(f"--ga {p!r}: not a twin optimize --json result ({e})") from None
    return runs


def report(columns: dict, twin, machine, profile, windows, options, ga: dict[str, list[dict]]) -> str:
    live = feasible(columns["status"], columns["stepping_ok"])
    n, nf = len(columns["index"]), int(live.sum())
    presets = ("paper", *_table5())
    printed = dict(zip(presets, evaluate(twin, [PRESETS[p] for p in presets], machine, profile, windows, options)))
    pos_of = {int(i): k for k, i in enumerate(columns["index"])}
    lines = [f"Grid: {n:,} designs evaluated, {nf:,} feasible (stepping check passed, not diverged), "
             f"{int((columns['status'] != 'ok').sum()):,} diverged.", ""]
    lines += ["| criterion | design | k | c | xs | zs | xd | zd | f1 | f2 | f3 | margin (N) | rank | of optimum |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def row(fit, label, d, m, best):
        vals = " | ".join(f"{v:.5g}" for v in d)
        metrics = " | ".join(f"{m[k]:.4f}" for k in ("f1", "f2", "f3", "stepping_margin_N"))
        ok = feasible(m["status"], m["stepping_ok"])
        rank = rank_of(columns, fit, m[fit]) if ok else "dead"
        share = f"{100 * m[fit] / best:.2f} %" if ok else "0 %"
        lines.append(f"| {fit} | {label} | {vals} | {metrics} | {rank} | {share} |")

    for fit in CRITERIA:
        if nf == 0:
            lines.append(f"| {fit} | (no feasible design) |" + " |" * 12)
            continue
        pos = np.flatnonzero(live)[np.argmax(columns[fit][live])]
        best = float(columns[fit][pos])
        grid_row = {k: columns[k][pos] for k in (*sweep_mod.RESULT_KEYS,)}
        d = [columns[f][pos] for f in FIELDS]
        row(fit, f"grid optimum (row {int(columns['index'][pos])})", d, grid_row, best)
        name = f"paper-{fit}"
        m = printed[name]
        row(fit, "Table 5 as printed", PRESETS[name].as_tuple(), {**m.as_dict(), "status": m.status}, best)
        gi = int(grid_index(level_indices(np.array(PRESETS[name].as_tuple())))[0])
        if gi in pos_of:
            k = pos_of[gi]
            row(fit, f"Table 5 grid point (row {gi})", [columns[f][k] for f in FIELDS],
                {c: columns[c][k] for c in sweep_mod.RESULT_KEYS}, best)
        for g in ga.get(fit, []):
            gm = evaluate(twin, [g["design"]], machine, profile, windows, options)[0]
            row(fit, f"{g['label']} ({g['evaluations']} evaluations, best first at {g['first_reached']})",
                g["design"].as_tuple(), {**gm.as_dict(), "status": gm.status}, best)
    m = printed["paper"]
    lines += ["", f"Original design (docs/paper.md): f1 {m.f1:.4f}, f2 {m.f2:.4f}, f3 {m.f3:.4f}, "
                  f"stepping margin {m.stepping_margin_N:.2f} N ({'feasible' if m.stepping_ok else 'steps'})."]
    lines += ["", "rank: place among the feasible grid designs (1 = the optimum); of optimum: fitness as a "
                  "share of the grid optimum's."]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(ROOT / "recordings" / "paper_grid.csv"),
                   help="results CSV or .parquet (default recordings/paper_grid.csv); resumed if it exists")
    p.add_argument("--report", default=None, help="markdown tables (default: OUT with .md)")
    p.add_argument("--subset", type=int, metavar="N",
                   help="only N evenly spaced grid rows plus the Table 5 grid points (a quick try)")
    p.add_argument("--ga", action="append", default=[], metavar="JSON",
                   help="a `twin optimize --json` result to compare (repeatable; several per fitness, e.g. "
                        "the paper mode and the default)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--quick", action="store_true", help="--subset 8 --no-progress: seconds, for the tests")
    common.add_model_args(p, design=False)
    common.add_profile_args(p)
    common.add_backend_args(p)
    args = p.parse_args(argv)
    if args.quick:
        args.subset, args.no_progress = args.subset or 8, True
    try:
        twin, _, machine = common.model_design_machine(args)
        profile, windows, options = common.profile_windows_options(args)
        options = common.options_with_chunk(options, args)
        ga = _ga_runs(args.ga)
        plan = sweep_mod.paper_grid(machine)
        if args.subset is not None:
            if args.subset < 2:
                raise InputError(f"--subset needs N >= 2, got {args.subset}")
            plan = plan.subset(subset_rows(args.subset))
        out = Path(args.out)
        report_path = Path(args.report) if args.report else out.with_suffix(".md")
        out.parent.mkdir(parents=True, exist_ok=True)
        check_writable(out, "--out")
        check_writable(report_path, "--report")
        with common.backend_from_args(args) as backend:
            print(f"paper grid: {len(plan):,} designs on {backend.describe()} -> {out}", file=sys.stderr)
            try:
                result = sweep_mod.run_sweep(twin, plan, out, backend=backend, profile=profile, windows=windows,
                                             options=options, progress=not args.no_progress)
            except sweep_mod.SweepInterrupted as e:
                print(f"paper grid: interrupted: {e.done:,} of {e.total:,} designs are in {str(out)!r}; "
                      f"run the same command again to resume", file=sys.stderr)
                return 130
        text = report(result.columns, twin, machine, profile, windows, options, ga)
        atomic_write_text(report_path, text + "\n")
        print(text)
        print(f"\n(tables written to {report_path})", file=sys.stderr)
        return 0
    except TwinError as e:
        print(f"paper_grid: error: {common.render(str(e))}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
