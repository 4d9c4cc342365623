"""The warp engine's correctness and throughput on whatever device Warp finds (a CUDA GPU, else the CPU).

    python scripts/gpu_bench.py                       # on a GPU: nworld 8,192 / 32,768 / 131,072, the whole paper grid
    python scripts/gpu_bench.py --quick               # on the CPU: nworld 32 / 64 / 128, a 256-design grid slice (minutes)
    python scripts/gpu_bench.py --nworld 1024 --grid 4096 --json out.json
    python scripts/gpu_bench.py --wrap-study          # what wrapping the drum angle buys (float32)

Three parts, written as JSON (--json, default recordings/gpu_bench_<device>.json):
1. correctness: 8 designs over the model's ranges (both corners, the middle, random points) on the
   warp engine and on the C engine (SimOptions()), the same 12 s spin-up; statuses, the worst
   relative difference of any metric, and the stepping margin's worst difference over M g fc;
2. throughput: twin.evaluate of nworld designs (a Latin hypercube over the ranges) in one device
   batch (SimOptions(engine="warp", worlds=nworld)), timed after a warm-up batch of the same shape
   (kernels compiled, graphs captured), with the seconds spent preparing the designs on the host,
   stepping on the device and building the metrics after; then the C engine (the default) on the
   first min(nworld, 1024) of the same designs on the same machine, for scale;
3. the paper's 262,144-design grid through `twin sweep --grid paper --engine warp` end to end, a
   whole process (start-up and CSV included); with --grid N only its first N designs (through
   `twin sweep --designs`), and the whole grid's time projected from them (said so in the JSON).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import itertools
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from twin import Design, SimOptions, SpinProfile, evaluate, load_model
from twin.core.metrics import GRAVITY, Windows

ROOT = Path(__file__).resolve().parent.parent
GRID = 8 ** 6


def across(twin, n: int, seed: int = 0) -> list[Design]:
    genes = twin.space().genes
    names = tuple(g.name for g in genes)
    lo, hi = np.array([g.low for g in genes]), np.array([g.high for g in genes])
    rng = np.random.default_rng(seed)
    rows = [lo, hi, (lo + hi) / 2] + [lo + rng.random(len(genes)) * (hi - lo) for _ in range(n - 3)]
    return [Design.of(names, row) for row in rows[:n]]


def lhs(twin, n: int, seed: int = 0) -> list[Design]:
    from scipy.stats import qmc

    genes = twin.space().genes
    names = tuple(g.name for g in genes)
    lo, hi = np.array([g.low for g in genes]), np.array([g.high for g in genes])
    u = qmc.LatinHypercube(d=len(genes), seed=seed).random(n)
    return [Design.of(names, row) for row in lo + u * (hi - lo)]


def correctness(twin, profile, windows) -> dict:
    designs = across(twin, 8)
    t = time.perf_counter()
    c = evaluate(twin, designs, None, profile, windows, SimOptions())
    t_c = time.perf_counter() - t
    t = time.perf_counter()
    w = evaluate(twin, designs, None, profile, windows, SimOptions(engine="warp"))
    t_w = time.perf_counter() - t
    m = twin.machine
    scale = m.machine_mass_kg * GRAVITY * m.friction
    worst, which, margin = 0.0, "", 0.0
    for a, b in zip(w, c):
        for f in dataclasses.fields(b):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if isinstance(y, float) and math.isfinite(y) and y != 0:
                if f.name == "stepping_margin_N":
                    margin = max(margin, abs(x - y) / scale)
                r = abs(x - y) / abs(y)
                if r > worst:
                    worst, which = r, f.name
    return {"designs": 8, "statuses_equal": [a.status for a in w] == [b.status for b in c],
            "statuses": [b.status for b in c], "worst_relative_difference": worst, "worst_metric": which,
            "stepping_margin_difference_over_Mgfc": margin, "c_engine_s": t_c, "warp_s_with_build": t_w}


def throughput(twin, profile, windows, nworld: int, repeat: int) -> dict:
    from twin.sim import warp_engine

    designs = lhs(twin, nworld, seed=1)
    opts = SimOptions(engine="warp", worlds=nworld, chunk=min(nworld, 1024))
    evaluate(twin, designs, None, profile, windows, opts)  # warm-up: the batch's model, data and graphs
    runs = []
    for _ in range(repeat):
        before = stages(twin, warp_engine)
        t = time.perf_counter()
        out = evaluate(twin, designs, None, profile, windows, opts)
        wall = time.perf_counter() - t
        runs.append((wall, {k: v - before[k] for k, v in stages(twin, warp_engine).items()}))
    wall, parts = min(runs, key=lambda r: r[0])
    return {"nworld": nworld, "designs": nworld, "wall_s": wall, "designs_per_s": nworld / wall,
            "ok": sum(m.status == "ok" for m in out), "seconds_by_stage": parts}


def stages(twin, warp_engine) -> dict:
    """Seconds the warp engine's device batches have spent so far: preparing designs, stepping, after."""
    out = {"prepare": 0.0, "device": 0.0, "post": 0.0}
    for v in twin.__dict__.get("_engine_bases", {}).values():
        if isinstance(v, warp_engine.Device):
            for k in out:
                out[k] += v.seconds[k]
    return out


def wrap_study(profile, windows) -> dict:
    """What wrapping the drum angle buys: the worst relative difference from the C engine of the
    steady amplitudes and f1-f3 on 8 designs, with the wrap (as shipped) and without it."""
    from twin.sim import warp_engine

    out = {}
    for name in ("washer2d", "washer2d_sidemotor"):
        for wrap in (True, False):
            warp_engine.WRAP_DRUM = wrap
            twin = load_model(name)  # a fresh model: its device batches are built with this setting
            designs = across(twin, 8)
            c = evaluate(twin, designs, None, profile, windows, SimOptions())
            w = evaluate(twin, designs, None, profile, windows, SimOptions(engine="warp"))
            worst = {k: max(abs(getattr(a, k) - getattr(b, k)) / abs(getattr(b, k)) for a, b in zip(w, c))
                     for k in ("x_ss_amp_mm", "z_ss_amp_mm", "f1", "f2", "f3")}
            out[f"{name}, {'wrapped' if wrap else 'not wrapped'}"] = worst
    warp_engine.WRAP_DRUM = True
    return out


def c_engine(twin, profile, windows, n: int) -> dict:
    """The C engine (the default, SimOptions()) on the same machine and designs, for scale."""
    designs = lhs(twin, n, seed=1)
    evaluate(twin, designs[:64], None, profile, windows, SimOptions())  # warm-up: its base
    t = time.perf_counter()
    evaluate(twin, designs, None, profile, windows, SimOptions())
    wall = time.perf_counter() - t
    return {"designs": n, "wall_s": wall, "designs_per_s": n / wall, "threads": SimOptions().threads()}


def grid_rows(n: int | None) -> tuple[list[str], list[tuple]]:
    from twin.core.space import PAPER_LEVELS

    names = list(PAPER_LEVELS)
    rows = itertools.product(*PAPER_LEVELS.values())
    return names, list(itertools.islice(rows, n)) if n else []


def grid(twin_bin: list[str], n: int | None, workdir: Path) -> dict:
    out = workdir / "grid.csv"
    if n:
        names, rows = grid_rows(n)
        src = workdir / "slice.csv"
        with src.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            w.writerows(rows)
        cmd = twin_bin + ["sweep", "--designs", str(src)]
    else:
        cmd = twin_bin + ["sweep", "--grid", "paper"]
    cmd += ["--engine", "warp", "--out", str(out), "--overwrite", "--no-progress"]
    t = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if run.returncode != 0:
        raise SystemExit(f"gpu_bench: {' '.join(cmd)} failed: {run.stderr.strip()[-400:]}")
    done = n or GRID
    shown = ["twin"] + [Path(c).name if c.startswith(str(workdir)) else c for c in cmd[len(twin_bin):]]
    res = {"command": " ".join(shown), "designs": done, "wall_s": wall, "designs_per_s": done / wall}
    if n:
        res["whole_grid_projected_s"] = GRID * wall / done
        res["note"] = f"the first {n} of the grid's {GRID} designs, the whole grid's time projected from them"
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="washer2d")
    p.add_argument("--nworld", type=int, nargs="+", default=None, help="device batch sizes (default 8192 32768 131072)")
    p.add_argument("--grid", type=int, default=None, help="run only the first N designs of the paper grid")
    p.add_argument("--quick", action="store_true", help="CPU-sized: nworld 32 64 128, a 256-design grid slice")
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--wrap-study", action="store_true",
                   help="only: what wrapping the drum angle buys (washer2d, washer2d_sidemotor; JSON to stdout)")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    from twin.sim import warp_engine

    nworld = a.nworld or ([32, 64, 128] if a.quick else [8192, 32768, 131072])
    n_grid = a.grid if a.grid is not None else (256 if a.quick else None)
    profile = SpinProfile()
    windows = Windows()
    if a.wrap_study:
        print(json.dumps(wrap_study(profile, windows), indent=1))
        return 0
    twin = load_model(a.model)
    dev = warp_engine.device()
    result = {"command": " ".join(["python", "scripts/gpu_bench.py", *(argv if argv is not None else sys.argv[1:])]),
              "load_average_at_start": list(os.getloadavg()), "cores": os.cpu_count(),
              "device": warp_engine.describe(), "device_kind": "gpu" if dev.startswith("cuda") else "cpu",
              "host": {"machine": platform.machine(), "processor": _cpu(), "python": platform.python_version()},
              "model": a.model, "profile": profile.as_dict(), "versions": _versions()}
    t = time.perf_counter()
    result["correctness"] = correctness(twin, profile, windows)
    print(json.dumps(result["correctness"]), flush=True)
    result["throughput"] = []
    for n in nworld:
        row = throughput(twin, profile, windows, n, a.repeat)
        print(json.dumps(row), flush=True)
        result["throughput"].append(row)
    result["c_engine"] = c_engine(twin, profile, windows, min(max(nworld), 1024))
    print(json.dumps(result["c_engine"]), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        result["paper_grid"] = grid([sys.executable, "-m", "twin"], n_grid, Path(tmp))
    print(json.dumps(result["paper_grid"]), flush=True)
    result["bench_s"] = time.perf_counter() - t
    path = Path(a.json or ROOT / "recordings" / f"gpu_bench_{result['device_kind']}.json")
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"written {path}")
    return 0


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _versions() -> dict:
    from importlib.metadata import version

    return {p: version(p) for p in ("mujoco", "mujoco-warp", "warp-lang")}


if __name__ == "__main__":
    sys.exit(main())
