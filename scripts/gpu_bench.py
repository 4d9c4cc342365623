"""The warp engine's throughput and parity on whatever device Warp finds (a CUDA GPU, else the CPU).

    python scripts/gpu_bench.py                    # a GPU: batches of 4,096 and 16,384 designs, a 32,768-design
                                                   # slice of the paper grid (sized for 8 min on one H100, compile included)
    python scripts/gpu_bench.py --grid all         # ... and the whole 262,144-design grid instead of the slice
    python scripts/gpu_bench.py --cpu              # Warp's CPU backend: one batch of 512 designs of a 2.5 s run,
                                                   # the host's work per design (the device's is the CPU's here)
    python scripts/gpu_bench.py --nworld 1024 --duration 12 --grid 4096 --json out.json
    python scripts/gpu_bench.py --wrap-study       # what wrapping the drum angle buys (float32)
    python scripts/gpu_bench.py --memory           # device memory per world, 2 s and 20 s runs, every shipped model
    python scripts/gpu_bench.py --parity           # every shipped model's worst difference from the C engine

For each batch size: twin.evaluate of that many designs (a Latin hypercube over the model's ranges)
in one device batch, after a warm-up batch of the same shape (kernels compiled, graphs captured),
with the stage split the engine measures (twin.sim.warp_engine.SECONDS, wall seconds): the host
preparing the batch (designs into arrays, the writer's values, the read-back's C-engine models),
the device (designs written, stepped, measured, results copied back: on the pool's thread) and the
host building the Metrics after; and the host's work as the CPU seconds of the calling thread
over the whole evaluate (time.thread_time: its bookkeeping included, its waits for the device not). Host and device overlap across batches, so a sweep runs at about
1 / max(host, device) per design. Parity: a sample of 16 designs of the largest timed batch on the
C engine; a metric further than 2e-4 relative from it (the near-zero 3D measures and the stepping
margin as tests/test_warp_engine.py judges them) makes the bench exit 1. Then the grid: `twin sweep
--engine warp` of the grid's first N designs (`--designs`) or the whole grid (`--grid paper`), a
whole process (start-up, compile and CSV included). A part that would overrun --budget (projected
from the part before) is skipped and said so. One JSON (--json, default
recordings/gpu_bench_<cpu|gpu>.json): device, versions, the stage split, designs/s, parity.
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
REL = 2e-4  # tests/test_warp_engine.py's tolerances
MARGIN = 1e-3
FLOOR = {"mm": 2 * 2.0 ** -23 * 1e3, "deg": 2 * 2.0 ** -23 * 180 / math.pi}


def lhs(twin, n: int, seed: int = 0) -> list[Design]:
    from scipy.stats import qmc

    genes = twin.space().genes
    names = tuple(g.name for g in genes)
    lo, hi = np.array([g.low for g in genes]), np.array([g.high for g in genes])
    u = qmc.LatinHypercube(d=len(genes), seed=seed).random(n)
    return [Design.of(names, row) for row in lo + u * (hi - lo)]


def worst_difference(twin, new, old) -> dict:
    """The worst relative difference of any finite metric (the near-zero 3D measures with float32's
    floor), the stepping margin's over M g fc, and whether the statuses agree."""
    m = twin.machine
    scale = m.machine_mass_kg * GRAVITY * m.friction
    worst, which, margin, failed = 0.0, "", 0.0, []
    for a, b in zip(new, old):
        for f in dataclasses.fields(b):
            pairs = ([(k, a.extra.get(k), v) for k, v in b.extra.items()] if f.name == "extra"
                     else [(f.name, getattr(a, f.name), getattr(b, f.name))])
            for k, x, y in pairs:
                if not isinstance(y, float) or isinstance(y, bool) or not math.isfinite(y):
                    if x != y and not (x != x and y != y):
                        failed.append(k)
                    continue
                if k == "stepping_margin_N":
                    margin = max(margin, abs(x - y) / scale)
                    continue
                floor = FLOOR.get(k.rsplit("_", 1)[-1], 0.0) if f.name == "extra" else 0.0
                r = max(0.0, abs(x - y) - floor) / abs(y) if y else (0.0 if abs(x) <= floor else math.inf)
                if r > worst:
                    worst, which = r, k
    statuses = [a.status for a in new] == [b.status for b in old]
    return {"designs": len(old), "statuses_equal": statuses, "worst_relative_difference": worst, "worst_metric": which,
            "stepping_margin_difference_over_Mgfc": margin, "unequal": sorted(set(failed)),
            "ok": statuses and worst <= REL and margin <= MARGIN and not failed}


def timed(twin, profile, windows, nworld: int) -> tuple[dict, list, list]:
    """One batch of nworld designs after a warm-up batch of the same shape; its stage split."""
    from twin.sim import warp_engine

    designs = lhs(twin, nworld, seed=1)
    opts = SimOptions(engine="warp", worlds=nworld, chunk=nworld)
    t = time.perf_counter()
    evaluate(twin, lhs(twin, nworld, seed=2), None, profile, windows, opts)  # warm-up: compile, build, capture
    warm = time.perf_counter() - t
    before = dict(warp_engine.SECONDS)
    t, cpu = time.perf_counter(), time.thread_time()
    out = evaluate(twin, designs, None, profile, windows, opts)
    wall, cpu = time.perf_counter() - t, time.thread_time() - cpu
    split = {k: warp_engine.SECONDS[k] - before[k] for k in before}
    row = {"nworld": nworld, "designs": nworld, "warm_up_s": warm, "wall_s": wall, "designs_per_s": nworld / wall,
           "ok": sum(m.status == "ok" for m in out), "seconds_by_stage": split,
           # the host's work: every CPU second of the calling thread (evaluate's own bookkeeping, preparing
           # the batch, building the Metrics; not its waits), on its own clock, so a busy machine does not inflate it
           "host_cpu_s": cpu, "host_us_per_design": 1e6 * cpu / nworld,
           "device_us_per_design": 1e6 * split["device"] / nworld,
           "overlapped_designs_per_s": nworld / max(cpu, split["device"])}
    return row, designs, out


def parity(twin, profile, windows, designs, got, n: int = 16) -> dict:
    """A sample of a timed batch (its first, its last, the rest drawn) on the C engine."""
    rng = np.random.default_rng(3)
    pick = sorted({0, len(designs) - 1, *rng.choice(len(designs), size=min(n, len(designs)) - 2, replace=False).tolist()})
    old = evaluate(twin, [designs[i] for i in pick], None, profile, windows, SimOptions())
    return worst_difference(twin, [got[i] for i in pick], old) | {"sampled": pick}


def launches_per_step(twin) -> dict:
    """Kernel launches in one step of the warp engine (MJWarp's step plus the engine's own kernels),
    counted on an uncaptured step: what a GPU replays per step from the captured graph."""
    import warp as wp
    import mujoco_warp as mjw

    from twin.sim.engine import base as writer

    base = writer.base_for(twin, SimOptions(engine="warp"), "metrics", twin.design, twin.machine)
    m = mjw.put_model(base.model)
    d = mjw.make_data(base.model, nworld=8)
    mjw.step(m, d)  # compiled
    count = [0]
    real = wp.launch

    def counting(*a, **k):
        count[0] += 1
        return real(*a, **k)

    wp.launch = counting
    try:
        mjw.step(m, d)
    finally:
        wp.launch = real
    return {"mjwarp_step": count[0], "engine": 4, "total": count[0] + 4,
            "note": "the engine's own per step: control, measure, wrap, tick"}


def wrap_study(profile, windows) -> dict:
    """What wrapping the drum angle buys: the worst relative difference from the C engine of the
    steady amplitudes and f1-f3 on 8 designs, with the wrap (as shipped) and without it."""
    from twin.sim import warp_device

    out = {}
    for name in ("washer2d", "washer2d_sidemotor"):
        for wrap in (True, False):
            warp_device.WRAP_DRUM = wrap
            twin = load_model(name)  # a fresh model: its device batches are built with this setting
            designs = lhs(twin, 8)
            c = evaluate(twin, designs, None, profile, windows, SimOptions())
            w = evaluate(twin, designs, None, profile, windows, SimOptions(engine="warp"))
            worst = {k: max(abs(getattr(a, k) - getattr(b, k)) / abs(getattr(b, k)) for a, b in zip(w, c))
                     for k in ("x_ss_amp_mm", "z_ss_amp_mm", "f1", "f2", "f3")}
            out[f"{name}, {'wrapped' if wrap else 'not wrapped'}"] = worst
    warp_device.WRAP_DRUM = True
    return out


def across(twin, n: int = 8, seed: int = 0) -> list[Design]:
    return twin.space().spread(n, seed)


def shipped(out: dict):
    """(name, model) of every shipped model the warp engine runs; the refused ones' reasons into out."""
    from twin.core.errors import TwinError
    from twin.model.twin_model import MODELS
    from twin.sim import warp_engine

    for name in MODELS:
        twin = load_model(name)
        try:
            warp_engine.refuse_unsupported(twin)
        except TwinError as e:
            out[name] = {"refused": str(e)}
            continue
        yield name, twin


def parity_all() -> dict:
    """tests/test_warp_engine.py's comparison, reported: every shipped model the warp engine runs, 8
    designs across its ranges (tilted washer3d_floor designs, the semi-active schedule included),
    2.5 s runs, each model's worst relative difference from the C engine."""
    profile = SpinProfile(duration_s=2.5)
    windows = Windows(transient=(0.0, 1.5), steady=(1.5, 2.5))
    out: dict = {}
    for name, twin in shipped(out):
        designs = across(twin)
        old = evaluate(twin, designs, None, profile, windows, SimOptions())
        new = evaluate(twin, designs, None, profile, windows, SimOptions(engine="warp"))
        out[name] = worst_difference(twin, new, old)
        print(name, json.dumps(out[name]), flush=True)
    return out


def memory(nworld: int = 64) -> dict:
    """Device memory per world (bytes: twin.sim.warp_engine.memory_per_world, on devices of nworld
    worlds) of a metrics batch for 2 s and 20 s runs, every shipped model the warp engine runs."""
    from twin.sim import warp_engine

    out: dict = {}
    for name, twin in shipped(out):
        opts = SimOptions(engine="warp")
        out[name] = {f"{s:g}_s": warp_engine.memory_per_world(twin, opts, s, nworld=nworld) for s in (2.0, 20.0)}
        print(name, out[name], flush=True)
    return {"nworld": nworld, "bytes_per_world": out}


def grid(n: int | None, workdir: Path) -> dict:
    """`twin sweep --engine warp` of the paper grid's first n designs (all: None), a whole process."""
    from twin.core.space import PAPER_LEVELS

    out = workdir / "grid.csv"
    if n:
        src = workdir / "slice.csv"
        with src.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(list(PAPER_LEVELS))
            w.writerows(itertools.islice(itertools.product(*PAPER_LEVELS.values()), n))
        args = ["sweep", "--designs", str(src)]
    else:
        args = ["sweep", "--grid", "paper"]
    args += ["--engine", "warp", "--out", str(out), "--overwrite", "--no-progress"]
    t = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "twin"] + args, capture_output=True, text=True)
    wall = time.perf_counter() - t
    shown = "twin " + " ".join(Path(a).name if a.startswith(str(workdir)) else a for a in args)
    if run.returncode != 0:
        return {"command": shown, "failed": run.stderr.strip()[-400:]}
    done = n or GRID
    return {"command": shown, "designs": done, "wall_s": wall, "designs_per_s": done / wall}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="washer2d")
    p.add_argument("--cpu", action="store_true", help="the CPU's sizes: one batch of 512 designs of a 2.5 s run, no grid")
    p.add_argument("--nworld", type=int, nargs="+", default=None, help="device batch sizes (default 4096 16384)")
    p.add_argument("--duration", type=float, default=None, help="seconds of each run (default 12; --cpu 2.5)")
    p.add_argument("--grid", default=None, help="N: the paper grid's first N designs (default 32768; --cpu 0: none); all")
    p.add_argument("--budget", type=float, default=480.0, help="seconds the whole bench may take (default 480)")
    p.add_argument("--wrap-study", action="store_true",
                   help="only: what wrapping the drum angle buys (washer2d, washer2d_sidemotor; JSON to stdout)")
    p.add_argument("--memory", action="store_true", help="only: device memory per world of every shipped model (JSON to stdout)")
    p.add_argument("--parity", action="store_true", help="only: every shipped model against the C engine (JSON to stdout; "
                   "exit 1 if one differs)")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    from twin.sim import warp_engine

    start = time.perf_counter()
    duration = a.duration or (2.5 if a.cpu else 12.0)
    profile = SpinProfile(duration_s=duration)
    windows = Windows.for_profile(profile) if duration >= 7 else Windows(transient=(0.0, 0.6 * duration),
                                                                         steady=(0.6 * duration, duration))
    if a.wrap_study:
        print(json.dumps(wrap_study(profile, windows), indent=1))
        return 0
    if a.memory:
        print(json.dumps(memory(), indent=1))
        return 0
    if a.parity:
        got = parity_all()
        print(json.dumps(got, indent=1))
        return 0 if all(v.get("ok", True) for v in got.values()) else 1
    nworld = a.nworld or ([512] if a.cpu else [4096, 16384])
    n_grid = {"all": None}.get(a.grid, int(a.grid)) if a.grid is not None else (0 if a.cpu else 32768)
    twin = load_model(a.model)
    dev = warp_engine.device()
    result = {"command": " ".join(["python", "scripts/gpu_bench.py", *(argv if argv is not None else sys.argv[1:])]),
              "load_average_at_start": list(os.getloadavg()), "cores": os.cpu_count(),
              "device": warp_engine.describe(), "device_kind": "gpu" if dev.startswith("cuda") else "cpu",
              "host": {"machine": platform.machine(), "processor": _cpu(), "python": platform.python_version()},
              "model": a.model, "profile": profile.as_dict(), "windows": windows.as_dict(), "versions": _versions(),
              "launches_per_step": launches_per_step(twin), "throughput": [], "skipped": []}
    last = None
    largest = None
    for n in sorted(nworld):
        spent = time.perf_counter() - start
        if last is not None and spent + 2.2 * last["wall_s"] * n / last["nworld"] > a.budget:
            result["skipped"].append(f"nworld {n}: projected past the {a.budget:g} s budget")
            continue
        row, designs, got = timed(twin, profile, windows, n)
        print(json.dumps(row), flush=True)
        result["throughput"].append(row)
        last, largest = row, (designs, got)
    if largest is not None:
        result["parity"] = parity(twin, profile, windows, *largest)
        print(json.dumps(result["parity"]), flush=True)
    if n_grid != 0:
        rate = last["designs_per_s"] if last else None
        want = n_grid or GRID
        spent = time.perf_counter() - start
        if rate and spent + want / rate + 60 > a.budget and a.grid is None:
            result["skipped"].append(f"grid slice of {want}: projected past the {a.budget:g} s budget")
        else:
            with tempfile.TemporaryDirectory() as tmp:
                result["paper_grid"] = grid(n_grid, Path(tmp))
            print(json.dumps(result["paper_grid"]), flush=True)
    result["bench_s"] = time.perf_counter() - start
    path = Path(a.json or ROOT / "recordings" / f"gpu_bench_{result['device_kind']}.json")
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"written {path}")
    if "parity" in result and not result["parity"]["ok"]:
        print(f"gpu_bench: the warp engine differs from the C engine on the sampled designs: {result['parity']}",
              file=sys.stderr)
        return 1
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
