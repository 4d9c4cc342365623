"""Throughput, in designs per second, of every way twin can evaluate designs (12 s spin-up, metrics included).

    .venv/bin/python scripts/bench.py                 # prints a markdown table
    .venv/bin/python scripts/bench.py --designs 256 --repeat 3

Rows: the batched rollout here (twin.evaluate.evaluate, one mujoco.rollout per chunk) on 2 cores
and on 1; one design at a time (twin.simulate called per design); the independent scipy
solve_ivp reference of the same equations (tests/reference_ode.py: at its test tolerances and at
a looser rtol 1e-6); and a Dask local cluster of 1 and 2 workers (twin.backend.DaskBackend, timed
after a warm-up task so that worker start-up and imports are reported separately). Each timing is
the best of --repeat runs. The designs are a Latin hypercube over the paper's ranges (seed 0).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # reference_ode lives with the tests

from reference_ode import reference, reference_metrics  # noqa: E402

from twin import load_model  # noqa: E402
from twin import space as space_mod  # noqa: E402
from twin.backend import DaskBackend, LocalBackend  # noqa: E402
from twin.design import FIELDS, Design  # noqa: E402
from twin.metrics import Windows, compute_metrics  # noqa: E402
from twin.profiles import SpinProfile  # noqa: E402
from twin.simulation import SimOptions, Trajectory, simulate  # noqa: E402


def best_of(repeat: int, fn) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def loose_reference_metrics(design, machine, profile, windows, dt=0.005, rtol=1e-6, atol=1e-9):
    """The reference ODE at a tolerance comparable to the twin's accuracy, sampled like the twin."""
    t = np.arange(int(round(profile.duration_s / dt)) + 1) * dt
    x, z, f_hor, f_ver = reference(design, machine, profile, t, rtol=rtol, atol=atol)
    zeros = np.zeros_like(t)
    traj = Trajectory(design=design, machine=machine, profile=profile, t=t, x=x, z=z, angle=zeros, spin=zeros,
                      spin_command=zeros, acc=np.zeros((t.size, 3)), tension=np.zeros((t.size, 4)),
                      force=np.stack([f_hor, -f_ver], axis=1))
    return compute_metrics(traj, windows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="designs/s of each evaluation path for a 12 s spin-up")
    p.add_argument("--designs", type=int, default=128, help="designs for the batched and Dask rows (default 128)")
    p.add_argument("--single", type=int, default=16, help="designs for the one-at-a-time row (default 16)")
    p.add_argument("--reference", type=int, default=3, help="designs for the solve_ivp rows (default 3)")
    p.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    p.add_argument("--no-dask", action="store_true", help="skip the Dask rows")
    args = p.parse_args(argv)

    twin = load_model()
    machine = twin.machine
    profile = SpinProfile(duration_s=12.0)
    windows = Windows()
    designs = [Design.of(FIELDS, row) for row in space_mod.continuous().lhs(args.designs, 0)]
    rows = []  # (method, n, seconds, note)

    def add(method, n, seconds, note=""):
        rows.append((method, n, seconds, note))
        print(f"  {method}: {n / seconds:.1f} designs/s", file=sys.stderr)

    load = os.getloadavg()[0]
    print(f"bench: {os.cpu_count()} cores, load average {load:.2f} at start", file=sys.stderr)
    evaluate = LocalBackend().evaluate
    evaluate(twin, designs[:4], machine, profile, windows, SimOptions(nthread=2))  # warm-up (pool, caches)
    for threads in (2, 1):
        opts = SimOptions(nthread=threads)
        add(f"batched rollout, local, {threads} thread{'s' if threads > 1 else ''}", len(designs),
            best_of(args.repeat, lambda: evaluate(twin, designs, machine, profile, windows, opts)),
            f"chunks of {opts.chunk}")
    fast = SimOptions(nthread=2, timestep_s=0.00625)  # scripts/convergence.py: worst error 0.34 %, not 0.17 %
    add("batched rollout, local, 2 threads, dt = 6.25 ms", len(designs),
        best_of(args.repeat, lambda: evaluate(twin, designs, machine, profile, windows, fast)),
        "--dt 0.00625: worst error 0.34 % (convergence study)")
    opts = SimOptions(nthread=1)
    single = designs[:args.single]
    add("one design at a time (simulate per design)", len(single),
        best_of(args.repeat, lambda: [compute_metrics(simulate(twin, d, machine, profile, opts)[0], windows)
                                      for d in single]), "1 thread")
    ref = designs[:args.reference]
    add("scipy solve_ivp reference (DOP853, rtol 1e-10)", len(ref),
        best_of(1, lambda: [reference_metrics(d, machine, profile, windows) for d in ref]), "tests/reference_ode.py")
    add("scipy solve_ivp reference (DOP853, rtol 1e-6)", len(ref),
        best_of(1, lambda: [loose_reference_metrics(d, machine, profile, windows) for d in ref]), "sampled every 5 ms")
    if not args.no_dask:
        for workers in (1, 2):
            t = time.perf_counter()
            with DaskBackend(workers=workers) as b:
                b.evaluate(twin, designs[:2], machine, profile, windows)  # workers import twin and mujoco
                start = time.perf_counter() - t
                add(f"Dask local cluster, {workers} worker{'s' if workers > 1 else ''}", len(designs),
                    best_of(args.repeat, lambda: b.evaluate(twin, designs, machine, profile, windows)),
                    f"{b.threads_per_task} rollout thread(s) per task; start-up {start:.1f} s")
    base = rows[0][1] / rows[0][2]
    print(f"\n12 s spin-up (RK4, dt = {SimOptions.timestep_s * 1e3:g} ms, metrics included); {os.cpu_count()} cores, "
          f"load average {load:.2f} at start; best of {args.repeat}.\n")
    print("| method | designs | wall (s) | designs/s | vs batched 2 threads | note |")
    print("|---|---:|---:|---:|---:|---|")
    for method, n, sec, note in rows:
        print(f"| {method} | {n} | {sec:.2f} | {n / sec:.1f} | {n / sec / base:.3g}x | {note} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
