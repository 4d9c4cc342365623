"""Live views: a run streams each generation into a real rerun process listening on loopback (here
`rerun --save`, the gRPC server a viewer is, writing what it receives), and a viewer that is not
there costs the run nothing it waits for."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from twin.cli import main
from twin.core.errors import InputError
from twin.recording import GEN_TIMELINE, RecordingReader
from twin.recording import live as live_mod
from twin.recording.live import CLOSE_S, check_target, open_live, spawn_viewer

RERUN = Path(sys.executable).parent / "rerun"
SHORT = ["--tau", "0.6", "--duration", "6", "--transient", "0:3", "--steady", "4:6"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _helpers() -> list[int]:
    """This process's live-view helpers still running."""
    out = []
    for d in Path("/proc").iterdir():
        try:
            if d.name.isdigit() and b"twin.recording.live" in (d / "cmdline").read_bytes() and \
                    int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == os.getpid():
                out.append(int(d.name))
        except (OSError, ValueError, IndexError):
            pass
    return out


def _wait_helpers(timeout_s: float = 20.0) -> None:
    t0 = time.monotonic()
    while _helpers() and time.monotonic() - t0 < timeout_s:
        time.sleep(0.1)
    for pid in _helpers():  # reap: a helper is our child until it exits
        os.waitpid(pid, 0)


@pytest.fixture
def viewer(tmp_path):
    """A rerun gRPC server on a free loopback port that saves what it receives; yields (url, rrd)."""
    if not RERUN.exists():
        pytest.skip("no rerun binary beside this python")
    port, rrd = _free_port(), tmp_path / "received.rrd"
    server = subprocess.Popen([str(RERUN), "--bind", "127.0.0.1", "--port", str(port), "--save", str(rrd)],
                              env={**os.environ, "CI": "true"}, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 20:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert server.poll() is None, "rerun --save exited"
            time.sleep(0.1)
        yield f"rerun+http://127.0.0.1:{port}/proxy", rrd, server
    finally:
        if server.poll() is None:
            os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()


def _stop(server) -> None:
    """End rerun --save (it writes what it receives as it comes; its native server does not catch a
    signal, so SIGINT and SIGTERM end it alike). SIGTERM, not SIGINT: a suite started in the background
    by a shell without job control starts with SIGINT ignored, and the server inherits that."""
    os.killpg(server.pid, signal.SIGTERM)
    server.wait(10)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # rerun --save writes none
def test_a_live_optimisation_fills_the_viewer_generation_by_generation(viewer, tmp_path, capsys):
    url, rrd, server = viewer
    record = tmp_path / "ga.rrd"
    assert main(["optimize", "--population", "6", "--generations", "3", "--seed", "4", "--quiet", *SHORT,
                 "--live", url, "--record", str(record)]) == 0
    assert f"live view: each step streams to the viewer found at {url}" in capsys.readouterr().err
    assert _helpers() == []  # the run ended its helper before it returned
    _stop(server)
    got = RecordingReader(rrd)
    gens, best = got.series("fitness/best", GEN_TIMELINE)
    file = RecordingReader(record)  # the run's own recording, written as without --live
    file_gens, file_best = file.series("fitness/best", GEN_TIMELINE)
    # every generation the run computed (its budget of 18 simulations, the polish's share included), as it was computed
    assert len(file_gens) >= 2 and gens.tolist() == file_gens.tolist() == list(range(len(file_gens)))
    np.testing.assert_array_equal(best, file_best)
    g, members = got.column("design_space/k_c/members", "Points2D:positions", GEN_TIMELINE)
    assert g.tolist() == gens.tolist() and all(len(m) >= 1 for m in members)
    assert got.static("design_space/k_c/x_title", "Points2D:labels")[0] == ["k [N/m]"]
    assert got.time_panel_timeline == GEN_TIMELINE
    # The layout of the run's recording: the same tabs and views, the best design's run in its tab,
    # and the time panel folded to its play bar.
    assert [v.name for v in got.views()] == [v.name for v in file.views()]
    assert "# Simulation: OK" in got.text("best/report") and got.panel_states["time_panel"] == "collapsed"


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_live_envelope_reaches_the_viewer(viewer):
    url, rrd, server = viewer
    assert main(["envelope", "--masses", "0.4,1.6", "--rpms", "600,1000", "--quiet", *SHORT, "--live", url]) == 0
    assert _helpers() == []
    _stop(server)
    got = RecordingReader(rrd)
    labels = got.static("envelope/heatmap/x_labels", "Points2D:labels")
    assert labels[-1] == ["600", "1000"]
    image = got.static("envelope/heatmap/cells", "Image:buffer")
    assert len(image) >= 1  # drawn as the cells came in


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_live_sweep_and_calibration_reach_the_viewer(viewer):
    url, rrd, server = viewer
    assert main(["sweep", "--lhs", "8", "--top", "1", "--no-progress", *SHORT, "--live", url]) == 0
    assert _helpers() == []
    live = open_live("calibration", url)  # the calibration's view, fed as twin calibrate feeds it
    names, keys = ["group_mass_kg", "unbalance_mass_kg"], ["x_ss_amp_mm", "z_ss_amp_mm"]
    for r in (0.5, 0.2, 0.3):
        live.send("batch", names, np.array([[40.0, 0.7], [41.0, 0.71]]), np.array([[r, -r], [2 * r, r]]), keys)
    live.close()
    assert _helpers() == []
    _stop(server)
    runs = [RecordingReader(rrd, recording=i) for i in range(2)]  # the viewer keeps each run as its own recording
    got = next(r for r in runs if "/progress/count" in r.entities)
    n, count = got.series("progress/count", "designs")
    assert n[-1] == 8 and count[-1][0] == 8  # every design of the sweep, chunk by chunk
    assert "/design_space/k_c/members" in got.entities and "/best/report" in got.entities  # and its best run
    got = next(r for r in runs if "/cost/best" in r.entities)
    rounds, best = got.series("cost/best", "round")
    np.testing.assert_allclose(best, [0.5, 0.08, 0.08])  # the best cost so far (sum of squared residuals)
    assert got.series("parameters/group_mass_kg", "round")[0].tolist() == [1, 2]  # logged when it improved


def test_no_viewer_there_costs_the_run_no_wait(tmp_path):
    """Nothing listens at the address: every step is queued at once and closing waits at most CLOSE_S."""
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    live = open_live("optimisation", url, genes=["k", "c"], units={}, lower=[4000, 100], upper=[12000, 500])
    row = dict(generation=0, best_fitness=1.0, mean_fitness=0.5, total_fitness=3.0, dead=0, evaluations=10,
               best_design={"k": 5000.0, "c": 300.0})
    t0 = time.perf_counter()
    for g in range(20):
        live.send("generation", row | {"generation": g}, np.full((10, 2), 5000.0), np.ones(10))
    sent = time.perf_counter() - t0
    assert live.viewer.state == "awaited" and live.ready.wait(60)
    t0 = time.perf_counter()
    live.close()
    closed = time.perf_counter() - t0
    # The helper logged what it had, waited FLUSH_S for a viewer and ended by itself, within CLOSE_S:
    # nothing is left running.
    assert sent < 0.5 and closed < CLOSE_S + 0.5 and live.dropped == 0
    assert _helpers() == []


@pytest.mark.parametrize("target", ["localhost:9876", "http://127.0.0.1:9876/proxy", "rerun+http://127.0.0.1:9876"])
def test_a_bad_live_address_is_refused(target, capsys):
    with pytest.raises(InputError, match="--live takes no value"):
        check_target(target)
    assert main(["optimize", "--population", "4", "--generations", "1", "--quiet", "--live", target]) == 2
    assert "--live takes no value (spawn a viewer) or a viewer's address" in capsys.readouterr().err


def test_a_helper_whose_run_is_gone_ends_within_a_second():
    """A run killed outright closes its end of the helper's input, as ending the input here does
    (without `close`, which would wait and end the helper itself): the helper passes on its last
    step, waits at most FLUSH_S for a viewer (none listens) and exits by itself within a second."""
    live = open_live("calibration", f"rerun+http://127.0.0.1:{_free_port()}/proxy")
    try:
        assert live.ready.wait(60)
        live.send("batch", ["m"], np.array([[1.0]]), np.array([[0.5]]))
        live.steps.put(None)  # the input ends: what the kernel does to a pipe whose writer died
        t0 = time.monotonic()
        live.process.wait(10)
        assert time.monotonic() - t0 < 1.0
    finally:
        live.close()
    assert _helpers() == []


def test_no_viewer_can_start_here_and_the_command_says_so(tmp_path, monkeypatch, capsys):
    """--live alone with nothing on the port and no display: no viewer is claimed, no helper
    started, and the run goes on into its recording."""
    monkeypatch.setattr(live_mod, "SPAWN_PORT", _free_port())
    for k in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(k, raising=False)
    record = tmp_path / "env.rrd"
    assert main(["envelope", "--masses", "0.4", "--rpms", "600", "--quiet", *SHORT, "--live",
                 "--record", str(record)]) == 0
    err = capsys.readouterr().err
    assert ("live view: no viewer could start (no display: DISPLAY and WAYLAND_DISPLAY are unset; nothing listens "
            f"on port {live_mod.SPAWN_PORT}); the run goes on and writes {record}") in err
    assert "spawn" not in err and record.is_file() and _helpers() == []


def test_a_started_viewer_is_told_apart_from_one_that_could_not_start():
    """`spawn_viewer` reports a viewer once it listens and keeps running, and the error of one
    that exits (as rerun's does without a display), here with stand-ins for the viewer."""
    port = _free_port()
    listener = [sys.executable, "-c", f"import socket, time; s = socket.create_server(('127.0.0.1', {port})); "
                                      "time.sleep(30)"]
    pid, why = spawn_viewer(port, listener)
    try:
        assert pid and why == ""
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    failing = [sys.executable, "-c", "import sys; print('INFO starting', file=sys.stderr); "
                                     "print('Error: winit EventLoopError: no display', file=sys.stderr); sys.exit(1)"]
    assert spawn_viewer(_free_port(), failing) == (
        None, "the viewer exited with status 1: Error: winit EventLoopError: no display")
