"""How far a model's metrics move with the batch layout: chunk size, thread count and backend.

    .venv/bin/python scripts/chunking.py                       # every shipped model, 32 designs, 12 s
    .venv/bin/python scripts/chunking.py --models washer2d_sidemotor --designs 64
    .venv/bin/python scripts/chunking.py --quick     # washer2d, 4 designs, 2 s (seconds, for the tests)

The same designs (a Latin hypercube over the model's declared space, seed 0, on the model's default
machine) run with SimOptions(chunk=1, nthread=1) as the reference (one design per MjModel), then
with other chunk sizes and thread counts, and on the one-model-per-design path (engine="models"); a
layout changes which designs share one MjModel (twin.sim.engine). Printed per model
and layout: the largest absolute and relative difference over every metric of every design, and
whether the rows are equal bit for bit. A model whose runs need MuJoCo's constraint solver batches
several designs per MjModel, and the solver's tolerance scales with that model's mean inertia: its
results depend on its neighbours. docs/usage.md#determinism quotes this script's output.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from twin import load_model
from twin.core.metrics import METRIC_KEYS, Windows
from twin.core.profiles import SpinProfile
from twin.evaluation.local import evaluate
from twin.model.twin_model import MODELS
from twin.sim import engine
from twin.sim.options import SimOptions

# (chunk, threads, engine); the first is the reference: one design per MjModel
LAYOUTS = ((1, 1, "worlds"), (4, 1, "worlds"), (64, 1, "worlds"), (64, 2, "worlds"), (7, 2, "worlds"),
           (64, 2, "models"))


def values(metrics) -> np.ndarray:
    """(designs, measures): every metric and extra measure, NaN where a run has none."""
    keys = sorted({k for m in metrics for k in m.as_dict()} - {"stepping_ok"})
    return np.array([[float(m.as_dict().get(k, math.nan)) for k in keys] for m in metrics])


def compare(ref: np.ndarray, got: np.ndarray) -> tuple[float, float, bool]:
    same = np.array_equal(ref, got, equal_nan=True)
    d = np.abs(ref - got)
    d = np.where(np.isnan(ref) & np.isnan(got), 0.0, d)
    rel = d / np.maximum(np.abs(ref), 1e-300)
    return float(np.nanmax(d)), float(np.nanmax(np.where(d > 0, rel, 0.0))), same


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default=",".join(MODELS), help="comma-separated shipped model names")
    ap.add_argument("--designs", type=int, default=32)
    ap.add_argument("--duration", type=float, default=12.0, help="spin-up length (s); windows: the defaults for it")
    ap.add_argument("--quick", action="store_true", help="washer2d, 4 designs, a 2 s spin-up (seconds, for the tests)")
    args = ap.parse_args(argv)
    if args.quick:
        args.models, args.designs, args.duration = "washer2d", 4, 2.0
    profile = SpinProfile(duration_s=args.duration)
    windows = Windows.for_profile(profile)
    if args.duration < 12.0:
        windows = Windows(transient=(0.0, args.duration / 2), steady=(args.duration * 2 / 3, args.duration))
    print("| model | solver (engine kind) | layout (chunk, threads, engine) | max abs diff | max rel diff | bit for bit |")
    print("|---|---|---|---|---|---|")
    for name in args.models.split(","):
        twin = load_model(name)
        space = twin.space()
        designs = space.designs(space.lhs(args.designs, 0))
        kind = engine.plan(twin).kind
        runs = {}
        for chunk, threads, eng in LAYOUTS:
            runs[chunk, threads, eng] = values(evaluate(twin, designs, None, profile, windows,
                                                        SimOptions(chunk=chunk, nthread=threads, engine=eng)))
        ref = runs[LAYOUTS[0]]
        for layout in LAYOUTS[1:]:
            a, r, same = compare(ref, runs[layout])
            print(f"| {name} | {kind} | {layout[0]}, {layout[1]}, {layout[2]} | {a:.2g} | {r:.2g} | "
                  f"{'yes' if same else 'no'} |")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
