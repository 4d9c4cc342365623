"""Throughput, in designs per second, of every way twin can evaluate designs (12 s spin-up, metrics included).

    .venv/bin/python scripts/bench.py                 # prints a markdown table (about 5 min)
    .venv/bin/python scripts/bench.py --designs 256 --repeat 3
    .venv/bin/python scripts/bench.py --worlds        # designs/s per thread by washers per MjModel
    .venv/bin/python scripts/bench.py --quick         # every row but the whole-process sweeps, tiny (the tests)

Rows, the engine of twin.sim.engine (SimOptions(engine="worlds"), the default) beside the one-model-
per-design path it replaced (engine="models"), in one run on one machine: twin.evaluation.local on 2 and
1 rollout threads; one design at a time; the independent scipy solve_ivp reference of the same
equations (tests/reference_ode.py, at its test tolerance and at rtol 1e-6); a Dask local cluster of
2 workers (timed after a warm-up task, so worker start-up is reported apart); whole-process
`twin sweep --designs CSV` of 200 and 1000 designs (start-up, CSV in and out included, peak
resident memory from /usr/bin/time); the paper's 262,144-design grid projected from an evenly
spread subset run through twin.studies.sweep.run_sweep; and the start-up of `twin --help` and
`twin simulate --help`. In-process timings are the best of --repeat runs; designs are a Latin
hypercube over the paper's ranges (seed 0).
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # reference_ode lives with the tests

from reference_ode import reference_metrics  # noqa: E402

from twin import load_model  # noqa: E402

from twin.sim import engine  # noqa: E402
from twin.core import space as space_mod  # noqa: E402
from twin.studies import sweep as sweep_mod  # noqa: E402
from twin.evaluation.backend import DaskBackend, LocalBackend  # noqa: E402
from twin.core.design import FIELDS, Design  # noqa: E402
from twin.core.metrics import Windows, compute_metrics  # noqa: E402
from twin.model.twin_model import MODELS  # noqa: E402
from twin.core.profiles import SpinProfile  # noqa: E402
from twin.sim.simulation import SimOptions, simulate  # noqa: E402

TWIN = [str(Path(sys.executable).parent / "twin")]
GRID = 8 ** 6
ENGINES = {"worlds": "engine (worlds)", "models": "one model per design"}


def best_of(repeat: int, fn) -> tuple[float, float]:
    """(wall s, CPU s of this process's threads) of the fastest of repeat runs."""
    runs = []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        runs.append((time.perf_counter() - t, time.process_time() - c))
    return min(runs)


def loose_reference_metrics(design, machine, profile, windows, dt=0.005, rtol=1e-6, atol=1e-9):
    """The reference ODE at a tolerance comparable to the twin's accuracy, sampled like the twin."""
    return reference_metrics(design, machine, profile, windows, dt=dt, rtol=rtol, atol=atol)


def timed_process(cmd: list[str]) -> tuple[float, float, float]:
    """(wall s, CPU s, peak resident MB) of a whole process."""
    t = time.perf_counter()
    out = subprocess.run(["/usr/bin/time", "-f", "%U %S %M", *cmd], capture_output=True, text=True)
    wall = time.perf_counter() - t
    if out.returncode:
        raise SystemExit(f"bench: {' '.join(cmd)} failed:\n{out.stderr}")
    user, system, kb = out.stderr.strip().splitlines()[-1].split()
    return wall, float(user) + float(system), int(kb) / 1024


def worlds_scan(args) -> int:
    """designs/s of one rollout thread by washers per MjModel, per shipped model (engine.WORLDS)."""
    counts = [int(n) for n in args.counts.split(",")]
    print(f"bench --worlds: load average {os.getloadavg()[0]:.2f} at start; one thread; best of {args.repeat}\n")
    print("| model | duration (s) | " + " | ".join(f"{n} worlds" for n in counts) + " |")
    print("|---|---:|" + "---:|" * len(counts))
    for name in MODELS:
        twin = load_model(name)
        space = twin.space()
        designs = [Design.of(tuple(g.name for g in space.genes), r) for r in space.lhs(2 * max(counts), 0)]
        duration = {"washer2d_sidemotor": 3.0}.get(name, 6.0)  # 0.5 ms steps: keep the scan short
        profile = SpinProfile(duration_s=duration)
        cells = []
        for n in counts:
            opts = SimOptions(nthread=1, worlds=n, chunk=len(designs))
            evaluate_fn = lambda: LocalBackend().evaluate(twin, designs, None, profile, Windows(  # noqa: E731
                transient=(0.0, duration / 2), steady=(duration / 2, duration)), opts)
            evaluate_fn()  # compiles the n-world model
            cells.append(f"{len(designs) / best_of(args.repeat, evaluate_fn)[0]:.0f}")
        print(f"| {name} | {duration:g} | " + " | ".join(cells) + " |", flush=True)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="designs/s of each evaluation path for a 12 s spin-up")
    p.add_argument("--designs", type=int, default=256, help="designs for the in-process and Dask rows (default 256)")
    p.add_argument("--single", type=int, default=16, help="designs for the one-at-a-time rows (default 16)")
    p.add_argument("--reference", type=int, default=3, help="designs for the solve_ivp rows (default 3)")
    p.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    p.add_argument("--sweeps", default="200,1000", help="whole-process twin sweep sizes (default 200,1000)")
    p.add_argument("--grid-subset", type=int, default=1000, help="paper-grid rows the projection runs (default 1000)")
    p.add_argument("--no-dask", action="store_true", help="skip the Dask rows")
    p.add_argument("--worlds", action="store_true", help="instead: designs/s per thread by washers per model")
    p.add_argument("--counts", default="1,4,8,16,32,64", help="with --worlds: the washers per model to try")
    p.add_argument("--quick", action="store_true",
                   help="seconds, for the tests: 4 designs (1 one at a time, 1 reference), a 3 s spin-up, best of 1, "
                        "no Dask, no whole-process sweep, a 4-row grid subset, start-up timed once")
    args = p.parse_args(argv)
    if args.worlds:
        return worlds_scan(args)
    if args.quick:
        args.designs, args.single, args.reference, args.repeat = 4, 1, 1, 1
        args.sweeps, args.grid_subset, args.no_dask = "", 4, True

    twin = load_model()
    machine = twin.machine
    profile = SpinProfile(duration_s=12.0)
    windows = Windows()
    if args.quick:
        profile, windows = SpinProfile(duration_s=3.0, tau_s=0.3), Windows(transient=(0.0, 1.5), steady=(2.0, 3.0))
    designs = [Design.of(FIELDS, row) for row in space_mod.continuous().lhs(args.designs, 0)]
    rows = []  # (method, n, seconds, note)

    def add(method, n, timing, note=""):
        seconds, cpu = timing if isinstance(timing, tuple) else (timing, None)
        rows.append((method, n, seconds, cpu, note))
        print(f"  {method}: {n / seconds:.1f} designs/s", file=sys.stderr, flush=True)

    load = os.getloadavg()[0]
    print(f"bench: {os.cpu_count()} cores, load average {load:.2f} at start", file=sys.stderr)
    plan = engine.plan(twin)
    evaluate = LocalBackend().evaluate
    for kind, label in ENGINES.items():
        evaluate(twin, designs[:64], machine, profile, windows, SimOptions(engine=kind))  # warm-up
        for threads in (2, 1):
            opts = SimOptions(nthread=threads, engine=kind)
            note = (f"{plan.worlds} washers per model, chunks of {opts.chunk}" if kind == "worlds"
                    else f"chunks of {opts.chunk}")
            add(f"{label}, {threads} thread{'s' if threads > 1 else ''}", len(designs),
                best_of(args.repeat, lambda: evaluate(twin, designs, machine, profile, windows, opts)), note)
    single = designs[:args.single]
    for kind, label in ENGINES.items():
        opts = SimOptions(nthread=1, engine=kind)
        add(f"one design at a time, {label}", len(single),
            best_of(args.repeat, lambda: [compute_metrics(simulate(twin, d, machine, profile, opts)[0], windows)
                                          for d in single]), "simulate per design, 1 thread")
    ref = designs[:args.reference]
    add("scipy solve_ivp reference (DOP853, rtol 1e-10)", len(ref),
        best_of(1, lambda: [reference_metrics(d, machine, profile, windows) for d in ref]), "tests/reference_ode.py")
    add("scipy solve_ivp reference (DOP853, rtol 1e-6)", len(ref),
        best_of(1, lambda: [loose_reference_metrics(d, machine, profile, windows) for d in ref]), "sampled every 5 ms")
    if not args.no_dask:
        for kind, label in ENGINES.items():
            t = time.perf_counter()
            with DaskBackend(workers=2) as b:
                opts = SimOptions(engine=kind)
                b.evaluate(twin, designs[:16], machine, profile, windows, opts)  # workers import twin, build bases
                start = time.perf_counter() - t
                add(f"Dask local cluster, 2 workers, {label}", len(designs),
                    best_of(args.repeat, lambda: b.evaluate(twin, designs, machine, profile, windows, opts)),
                    f"{b.threads_per_task} rollout thread per task; start-up {start:.1f} s")
    with tempfile.TemporaryDirectory() as tmp:
        memory = {}
        for n in (int(x) for x in args.sweeps.split(",") if x):
            source = Path(tmp) / f"designs{n}.csv"
            with source.open("w", newline="") as f:
                w = csv.writer(f)
                w.writerow(FIELDS)
                w.writerows(space_mod.continuous().lhs(n, 1).tolist())
            for kind, label in ENGINES.items():
                out = Path(tmp) / f"out_{kind}_{n}.csv"
                wall, cpu, mb = timed_process(TWIN + ["sweep", "--designs", str(source), "--out", str(out),
                                                      "--overwrite", "--no-progress", "--engine", kind])
                memory[kind, n] = mb
                add(f"`twin sweep --designs` {n}, {label}", n, (wall, cpu), f"whole process; peak RSS {mb:.0f} MB")
        grid = sweep_mod.paper_grid(machine)
        sub = grid.subset(np.linspace(0, GRID - 1, args.grid_subset).round().astype(np.int64))
        projected = {}
        for kind, label in ENGINES.items():
            out = Path(tmp) / f"grid_{kind}.csv"
            sec, cpu = best_of(1, lambda: sweep_mod.run_sweep(twin, sub, out, profile=profile, windows=windows,
                                                              options=SimOptions(engine=kind), overwrite=True))
            projected[kind] = GRID * sec / len(sub) / 60
            add(f"paper grid, {len(sub)} of {GRID:,} rows, {label}", len(sub), (sec, cpu),
                f"projects the whole grid at {projected[kind]:.0f} min")
    startup = {}
    for cmd in (["--help"], ["simulate", "--help"]):
        times = [timed_process(TWIN + cmd)[0] for _ in range(1 if args.quick else 5)]
        startup[" ".join(cmd)] = min(times)

    base = rows[0][1] / rows[0][2]
    print(f"\n{profile.duration_s:g} s spin-up (RK4, dt = 5 ms, metrics included); {os.cpu_count()} cores, load average {load:.2f} at "
          f"start; best of {args.repeat} in process. CPU: this process's threads (Dask: its workers are not "
          "counted), per design; 2 idle cores give at most 2000 / CPU designs/s.\n")
    print("| method | designs | wall (s) | designs/s | vs engine 2 threads | CPU (ms/design) | note |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for method, n, sec, cpu, note in rows:
        cpu_text = f"{1e3 * cpu / n:.1f}" if cpu is not None and "Dask" not in method else "-"
        print(f"| {method} | {n} | {sec:.2f} | {n / sec:.1f} | {n / sec / base:.3g}x | {cpu_text} | {note} |")
    print(f"\nEngine plan for washer2d: {plan.worlds} washers per model, designs written into the {plan.writer} model.")
    print(f"Start-up (best of {1 if args.quick else 5}, whole process): " + "; ".join(f"`twin {k}` {v:.2f} s" for k, v in startup.items()))
    print("Paper grid projected: " + "; ".join(f"{ENGINES[k]} {v:.0f} min" for k, v in projected.items()))
    print("Peak resident memory of `twin sweep`: " + "; ".join(f"{ENGINES[k]} {n} designs {mb:.0f} MB"
                                                               for (k, n), mb in memory.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
