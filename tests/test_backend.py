"""Evaluation backends: local and Dask give the same metrics bit for bit; bad clusters fail fast, in one line."""

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from twin.evaluation import backend as backend_mod
from twin.cli.common import backend_from_args
from twin.evaluation.backend import DaskBackend, LocalBackend
from twin.core.design import FIELDS, Design
from twin.core.errors import InputError, TwinError
from twin.evaluation.local import evaluate
from twin.core.metrics import Windows
from twin.core.profiles import SpinProfile
from twin.sim.simulation import SimOptions

# A 3 s spin-up keeps every test fast; the windows fit inside it.
PROFILE = SpinProfile(duration_s=3.0)
WINDOWS = Windows(transient=(0.0, 1.5), steady=(2.0, 3.0))


def designs(n, seed=1):
    rng = np.random.default_rng(seed)
    lo = np.array([5000, 150, 0.03, 0.09, 0.03, 0.10])
    hi = np.array([7500, 400, 0.13, 0.233, 0.13, 0.207])
    out = [Design.of(FIELDS, lo + rng.random(6) * (hi - lo)) for _ in range(n)]
    # Far too stiff for RK4 at 5 ms (omega dt > 2.8): diverges, so NaN rows are compared too.
    out[3] = out[3].replace(k=2e7)
    return out


def same(a, b) -> bool:
    """Bit-for-bit equality of two Metrics, NaN equal to NaN."""
    for k in a.__dataclass_fields__:
        x, y = getattr(a, k), getattr(b, k)
        if isinstance(x, float) and math.isnan(x):
            if not (isinstance(y, float) and math.isnan(y)):
                return False
        elif x != y:
            return False
    return True


def test_local_backend_is_twin_evaluate_bit_for_bit(twin_model):
    ds = designs(12)
    ref = evaluate(twin_model, ds, None, PROFILE, WINDOWS, SimOptions())
    assert [m.status for m in ref].count("diverged") == 1
    seen = []
    got = LocalBackend().evaluate(twin_model, ds, None, PROFILE, WINDOWS, SimOptions(chunk=5, nthread=1),
                                  progress=seen.append)
    assert seen == [5, 5, 2]
    assert all(same(a, b) for a, b in zip(ref, evaluate(twin_model, ds, None, PROFILE, WINDOWS, backend=LocalBackend())))
    assert all(same(a, b) for a, b in zip(ref, got)) and len(got) == len(ref)


def test_dask_local_cluster_matches_local_bit_for_bit(twin_model):
    ds = designs(20)
    machines = [twin_model.machine.replace(unbalance_angle_rad=0.1 * i) for i in range(20)]
    ref = evaluate(twin_model, ds, machines, PROFILE, WINDOWS, SimOptions())
    with DaskBackend(workers=2) as b:
        assert len(b.client.nthreads()) == 2 and b.threads_per_task >= 1
        assert b.chunk_size(20, SimOptions()) == 10  # ceil(20 designs / 2 worker threads) > MIN_TASK_DESIGNS
        assert b.chunk_size(5000, SimOptions()) == SimOptions().chunk
        got = b.evaluate(twin_model, ds, machines, PROFILE, WINDOWS, SimOptions())
        via_keyword = evaluate(twin_model, ds, machines, PROFILE, WINDOWS, SimOptions(), backend=b)
        assert all(same(a, c) for a, c in zip(got, via_keyword))
        # A user mistake found inside a worker (the model cannot hold this machine) comes back as
        # the same one-line TwinError.
        light = twin_model.machine.replace(group_mass_kg=0.8, unbalance_mass_kg=0.7)
        with pytest.raises(TwinError, match="is not more than"):
            b.evaluate(twin_model, ds[:2], light, PROFILE, WINDOWS, SimOptions())
    assert len(got) == 20 and all(same(a, b) for a, b in zip(ref, got))


def test_unreachable_scheduler_fails_fast_in_one_line():
    t = time.perf_counter()
    with pytest.raises(InputError, match=r"cannot reach the Dask scheduler at 'tcp://127.0.0.1:1' within 1 s"):
        DaskBackend(scheduler="tcp://127.0.0.1:1", timeout_s=1.0)
    assert time.perf_counter() - t < 4.0  # 1 s timeout plus Client setup, never a hang
    with pytest.raises(InputError, match="missing port"):
        DaskBackend(scheduler="not-an-address", timeout_s=1.0)


def test_unreachable_scheduler_cli_exit_2(monkeypatch, capsys, tmp_path):
    from twin.cli import main

    monkeypatch.setattr(backend_mod, "CONNECT_TIMEOUT_S", 1.0)
    rc = main(["sweep", "--lhs", "4", "--top", "1", "--scheduler", "tcp://127.0.0.1:1", "--no-progress",
               "--duration", "3", "--transient", "0:1.5", "--steady", "2:3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err[-1].startswith("twin sweep: error: cannot reach the Dask scheduler") and "Traceback" not in "\n".join(err)
    bad = tmp_path / "sched.json"
    bad.write_text("{not json")
    assert main(["sweep", "--lhs", "4", "--top", "1", "--scheduler", str(bad)]) == 2
    assert "not a readable Dask scheduler file" in capsys.readouterr().err


class Args:
    def __init__(self, backend=None, scheduler=None, workers=None, chunk=None):
        self.backend, self.scheduler, self.workers, self.chunk = backend, scheduler, workers, chunk


def test_backend_from_args_combinations():
    assert isinstance(backend_from_args(Args()), LocalBackend)
    assert isinstance(backend_from_args(Args(backend="local")), LocalBackend)
    for bad, msg in ((Args(backend="local", workers=2), "need --backend dask"),
                     (Args(backend="dask"), "exactly one of"),
                     (Args(scheduler="tcp://x:1", workers=2), "exactly one of"),
                     (Args(workers=0), "integer >= 1"),
                     (Args(chunk=0), "--chunk must be >= 1")):
        with pytest.raises(InputError, match=msg):
            backend_from_args(bad)


def test_external_scheduler_and_worker(twin_model, tmp_path):
    """`dask scheduler` + `dask worker` processes, as docs/usage.md tells a user to start them; twin
    connects through the scheduler file and gets the local rows (the scheduler must unpickle the
    graph, so this also proves twin.evaluation.backend.evaluate_chunk is importable there)."""
    bindir = Path(sys.executable).parent
    sched_file = tmp_path / "sched.json"
    common = ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]  # no clash on :8787
    procs = [subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--scheduler-file", str(sched_file), *common],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)]
    try:
        # The worker waits for the scheduler file itself, so both start at once; no nanny process.
        procs.append(subprocess.Popen([str(bindir / "dask"), "worker", "--scheduler-file", str(sched_file),
                                       "--nthreads", "1", "--no-nanny", "--memory-limit", "1GiB", *common],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path))
        deadline = time.time() + 30
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.05)
        ds = designs(10)
        ref = evaluate(twin_model, ds, None, PROFILE, WINDOWS, SimOptions())
        with DaskBackend(scheduler=str(sched_file)) as b:
            assert b.address == json.loads(sched_file.read_text())["address"]
            got = b.evaluate(twin_model, ds, None, PROFILE, WINDOWS, SimOptions())
        assert all(same(a, b) for a, b in zip(ref, got))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
