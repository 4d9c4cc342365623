"""Rerun recordings read back with rerun's own reader: content, layout, `rerun rrd verify`, bad paths."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from twin.core import names
from twin.cli import main
from twin import load_model
from twin.core.design import FIELDS, preset
from twin.core.errors import InputError
from twin.core.metrics import Windows, compute_metrics, stepping_margin
from twin.core.profiles import RPM, SpinProfile
from twin.recording import (RecordingError, RecordingReader, read_series, record_measurement, record_optimization,
                            record_simulation)
from twin.sim.simulation import SimOptions, simulate

RERUN = Path(sys.executable).parent / "rerun"
# Durations are stored as integer nanoseconds: times read back agree to half a nanosecond.
TIME_TOL_S = 1e-9
# Positions and transforms are float32 components in rerun: ~6e-8 relative on coordinates <= 1 m.
FLOAT32_TOL_M = 1e-6
SHORT = dict(profile=SpinProfile(duration_s=3.0), windows=Windows(transient=(0.0, 1.0), steady=(2.0, 3.0)))



def _titled(reader, *titles) -> bool:
    """Every title begins the name of a view or container of the file (a chart's name goes on
    with the colour of each of its series)."""
    names = reader.view_names()
    return all(any(n == t or n.startswith((t + ":", t + " (")) for n in names) for t in titles)

def verify(path):
    p = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True,
                       env={**os.environ, "CI": "true"})
    return p.returncode, p.stdout + p.stderr


@pytest.fixture(scope="module")
def run12(twin_model):
    """The default 12 s spin-up (2401 samples at 5 ms) and its metrics."""
    traj = simulate(twin_model)[0]
    return traj, compute_metrics(traj, Windows())


@pytest.fixture(scope="module")
def sim_file(twin_model, run12, tmp_path_factory):
    traj, metrics = run12
    path = tmp_path_factory.mktemp("rec") / "sim.rrd"
    t0 = time.perf_counter()
    record_simulation(path, twin_model, traj, metrics, Windows())
    return path, time.perf_counter() - t0


def test_simulation_recording_holds_the_simulated_series(run12, sim_file):
    traj, _ = run12
    path, _ = sim_file
    r = RecordingReader(path)
    expected = {"/plots/displacement/x", "/plots/displacement/z", "/plots/displacement/radial",
                "/plots/displacement/transient_window", "/plots/displacement/steady_window", "/plots/spin/rpm",
                "/plots/force/f_hor", "/plots/force/f_ver", "/plots/stepping/margin", "/report", "/status",
                "/world", "/world/cabinet/cabinet_outline", "/world/tub", "/world/tub/tub_shell", "/world/tub/drum",
                "/world/tub/drum/unbalance/unbalance_marker", "/world/tub/drum/spoke"}
    expected |= {f"/world/suspension/{e}" for e in names.ELEMENTS} | {f"/plots/tension/{e}" for e in names.ELEMENTS}
    assert expected <= r.entities
    margin = stepping_margin(traj.f_hor, traj.f_ver, traj.machine.machine_mass_kg, traj.machine.friction)
    for entity, want in (("x", traj.x * 1e3), ("z", traj.z * 1e3), ("radial", np.hypot(traj.x, traj.z) * 1e3)):
        t, v = r.series(f"plots/displacement/{entity}")
        assert len(t) == len(traj.t) == 2401
        np.testing.assert_allclose(t, traj.t, rtol=0, atol=TIME_TOL_S)
        np.testing.assert_array_equal(v, want)  # float64 end to end: bit for bit
    for entity, want in (("spin/rpm", traj.spin / RPM), ("force/f_hor", traj.f_hor), ("force/f_ver", traj.f_ver),
                         ("stepping/margin", margin), ("tension/damper2", traj.tension[:, 3])):
        np.testing.assert_array_equal(read_series(path, f"plots/{entity}")[1], want)
    # The windows are marked over their own time spans.
    t, v = r.series("plots/displacement/steady_window")
    assert t.tolist() == [10.0, 12.0] and v.shape == (2, 2) and v[0, 0] == -v[0, 1] > 0
    text = r.text()
    assert "# Simulation: OK" in text and "| k [N/m] | 6155 |" in text and "| stepping_ok | pass |" in text
    assert "x_ss_amp_mm" in text and "duration_s" in text and "group_mass_kg" in text
    assert r.recordings and r.blueprints
    assert _titled(r, "Machine (3D)", "Tub displacement [mm]", "Drum speed [rpm]", "Cabinet forces [N]",
                   "Stepping margin [N]", "Report")


def test_scene_moves_like_the_mjcf(twin_model, run12, sim_file):
    """Composing the logged transforms puts the unbalance and the element ends where MuJoCo puts them."""
    traj, _ = run12
    r = RecordingReader(sim_file[0])
    model = twin_model.compile(traj.design, traj.machine)
    data = mujoco.MjData(model)
    _, tub = r.column("world/tub", "Transform3D:translation", "sim_time")
    _, drum = r.column("world/tub/drum", "Transform3D:quaternion", "sim_time")
    _, strips = r.column("world/suspension/damper1", "LineStrips3D:strips", "sim_time")
    _, labels = r.column("world/suspension/damper1", "LineStrips3D:labels", "sim_time")
    ub_local = r.static("world/tub/drum/unbalance", "Transform3D:translation")[0][0]
    qadr = {j: model.jnt_qposadr[model.joint(j).id] for j in (*names.TUB_JOINTS, names.DRUM_JOINT)}
    for i in (0, 400, 1000, 2400):
        data.qpos[qadr["tub_x"]], data.qpos[qadr["tub_z"]] = traj.x[i], traj.z[i]
        data.qpos[qadr[names.DRUM_JOINT]] = traj.angle[i] - traj.machine.unbalance_angle_rad
        mujoco.mj_kinematics(model, data)
        qx, qy, qz, qw = drum[i][0]
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, np.array([qw, qx, qy, qz], float))
        ub = np.asarray(tub[i][0]) + rot.reshape(3, 3) @ np.asarray(ub_local)
        np.testing.assert_allclose(ub, data.body(names.UNBALANCE_BODY).xpos, atol=FLOAT32_TOL_M)
        np.testing.assert_allclose(np.stack(strips[i][0]), [data.site("damper1_cabinet").xpos,
                                                            data.site("damper1_tub").xpos], atol=FLOAT32_TOL_M)
        assert labels[i][0] == f"damper1 {traj.tension[i, 2]:+.0f} N"
    # The unbalance really goes round: at 900 rpm it sits on both sides of the drum within a few samples.
    assert not np.allclose(drum[2000][0], drum[2001][0])


# Float32 end points (~0.06 um at 1 m); on the floor model the tub's slide coordinates come from
# world-frame x, z, so the cabinet's tilt times the tub's travel adds a little (0.65 um measured).
SCENE_TOL_M = {"washer2d": 0.5e-6, "washer3d": 0.5e-6, "washer2d_floor": 5e-6, "washer3d_floor": 0.5e-6}


@pytest.mark.parametrize("name", sorted(SCENE_TOL_M))
def test_scene_follows_every_shipped_model(name, tmp_path):
    """The drawn spring lengths equal the lengths implied by the simulated spring tension, for a
    fixed cabinet (washer2d), a free tub with front/rear pairs (washer3d) and a cabinet on feet."""
    twin = load_model(name)
    grav = twin.contract.needs_gravity
    traj = simulate(twin, profile=SpinProfile(duration_s=2.0), options=SimOptions(gravity=grav))[0]
    assert traj.ok
    path = record_simulation(tmp_path / f"{name}.rrd", twin, traj, None, Windows((0.0, 1.0), (1.5, 2.0)))
    r = RecordingReader(path)
    model = twin.compile(traj.design, traj.machine, gravity=grav)
    springs = [j for j, e in enumerate(traj.elements) if model.tendon_damping[model.tendon(e).id] == 0]
    assert len(springs) >= 2
    for j in springs:
        e = traj.elements[j]
        i = model.tendon(e).id
        _, strips = r.column(f"world/suspension/{e}", "LineStrips3D:strips", "sim_time")
        length = np.array([np.linalg.norm(np.subtract(*np.stack(row[0]))) for row in strips])
        implied = model.tendon_lengthspring[i][1] + traj.tension[:, j] / model.tendon_stiffness[i]
        assert np.ptp(implied) > 5e-3  # the springs really move
        np.testing.assert_allclose(length, implied, rtol=0, atol=SCENE_TOL_M[name])
    assert "3D scene:" not in r.text()  # nothing had to be left out or approximated away


def test_simulation_records_fast(sim_file):
    # a 12 s run must record in well under 2 s; this 2401-sample run takes ~0.05-0.1 s
    # on an idle 2-core machine, so 2 s leaves a 20x margin for a loaded one.
    assert sim_file[1] < 2.0


def test_diverged_simulation_records_and_says_so(twin_model, tmp_path):
    traj = simulate(twin_model, preset("paper").replace(k=1e9), profile=SHORT["profile"])[0]
    assert not traj.ok
    path = record_simulation(tmp_path / "div.rrd", twin_model, traj, None, SHORT["windows"])
    assert verify(path)[0] == 0
    r = RecordingReader(path)
    assert r.text().startswith("# Simulation: DIVERGED") and "**DIVERGED**" in r.text()
    assert "| x_ss_amp_mm | NaN |" in r.text()
    assert r.static("status", "TextLog:text")[0][0].startswith("DIVERGED")
    assert r.static("world/status", "Points3D:labels")[0][0].startswith("DIVERGED")
    t, x = r.series("plots/displacement/x")
    assert len(t) == len(traj.t)
    np.testing.assert_array_equal(x, traj.x * 1e3)


def _ga_inputs(n_gen=4, n_pop=6, seed=3):
    rng = np.random.default_rng(seed)
    history, population, pareto = [], [], []
    for g in range(n_gen):
        d = np.column_stack([rng.uniform(5000, 7500, n_pop), rng.uniform(150, 400, n_pop),
                             rng.uniform(.03, .13, n_pop), rng.uniform(.09, .23, n_pop),
                             rng.uniform(.03, .13, n_pop), rng.uniform(.10, .21, n_pop)])
        f = rng.uniform(20, 100, n_pop)
        f[0] = 0.0  # a dead member
        b = int(np.argmax(f))
        history.append(dict(generation=g, best_fitness=float(f[b]), mean_fitness=float(f.mean()),
                            total_fitness=float(f.sum()), dead=1, evaluations=n_pop * (g + 1),
                            best_design=dict(zip(FIELDS, d[b].tolist()))))
        population.append((d, f))
        pareto.append(rng.uniform(10, 60, (g + 2, 2)))
    return history, population, pareto


def test_optimization_recording(twin_model, tmp_path):
    history, population, pareto = _ga_inputs()
    best = simulate(twin_model, preset("paper-f3"), profile=SHORT["profile"])[0]
    path = record_optimization(tmp_path / "opt.rrd", history, best, None, twin_model, SHORT["windows"],
                               population, pareto, objective_names=("f1", "f2"))
    assert verify(path)[0] == 0
    r = RecordingReader(path)
    assert {"/fitness/best", "/fitness/mean", "/fitness_total", "/population/dead", "/population/evaluations",
            "/best_design/k", "/best_design/c", "/best_design/xs", "/best_design/zd", "/design_space/k_c/members",
            "/design_space/xs_zs/members", "/design_space/xd_zd/members", "/pareto/front",
            "/pareto/line", "/report", "/best/world/tub", "/best/plots/displacement/x", "/best/report"} <= r.entities
    g, best_f = r.series("fitness/best", "generation")
    assert g.tolist() == [0, 1, 2, 3] and best_f.tolist() == [h["best_fitness"] for h in history]
    assert r.series("fitness_total", "generation")[1].tolist() == [h["total_fitness"] for h in history]
    assert r.series("population/dead", "generation")[1].tolist() == [1, 1, 1, 1]
    assert r.series("best_design/k", "generation")[1].tolist() == [h["best_design"]["k"] for h in history]
    lengths = np.column_stack([r.series(f"best_design/{f}", "generation")[1] for f in FIELDS[2:]])
    np.testing.assert_array_equal(lengths, [[h["best_design"][f] * 1e3 for f in FIELDS[2:]] for h in history])
    g, members = r.column("design_space/k_c/members", "Points2D:positions", "generation")
    assert g.tolist() == [0, 1, 2, 3] and [len(m) for m in members] == [6] * 4
    pos = np.concatenate([np.stack(m) for m in members])
    assert pos.min() >= 0 and pos[:, 0].max() <= 1.6 and pos[:, 1].max() <= 1  # inside the chart's box
    _, colors = r.column("design_space/k_c/members", "Points2D:colors", "generation")
    grey = (150 << 24) | (150 << 16) | (150 << 8) | 255  # packed RGBA
    assert all(list(row).count(grey) == 1 for row in colors)  # member 0 is dead in every generation
    assert len({int(c) for c in colors[0]}) > 2  # the living members spread over the colour map
    _, fronts = r.column("pareto/front", "Points2D:positions", "generation")
    assert [len(f) for f in fronts] == [2, 3, 4, 5]
    np.testing.assert_array_equal(r.series("best/plots/displacement/x")[1], best.x * 1e3)
    assert "# Optimisation: 4 generations" in r.text() and "# Simulation: OK" in r.text("best/report")
    assert _titled(r, "Fitness: best red, mean blue", "Optimisation", "Best design", "Machine (3D)",
                   "Best k [N/m]", "Best c [N s/m]", "Best xs zs xd zd [mm]")
    assert "Pareto front: f2 vs f1" in r.view_names()


def test_optimization_recording_without_extras_and_bad_history(tmp_path):
    history, _, _ = _ga_inputs(n_gen=2)
    path = record_optimization(tmp_path / "h.rrd", history)
    r = RecordingReader(path)
    assert "/fitness/best" in r.entities and not any(e.startswith(("/best/", "/pareto")) for e in r.entities)
    bad = [{k: v for k, v in history[0].items() if k != "dead"}]
    with pytest.raises(InputError, match=r"history\[0\] lacks keys dead"):
        record_optimization(tmp_path / "bad.rrd", bad)
    with pytest.raises(InputError, match="population has 1 entries but the history has 2"):
        record_optimization(tmp_path / "bad.rrd", history, population=[(np.zeros((2, 6)), np.zeros(2))])
    with pytest.raises(InputError, match=r"pareto\[1\] must be an array \(n, 2\)"):
        record_optimization(tmp_path / "bad.rrd", history, pareto=[np.zeros((1, 2)), np.zeros((3, 3))])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.rrd"]  # nothing half-written


def _measurement(n=800, fs=400.0):
    rng = np.random.default_rng(7)
    t = np.arange(n) / fs
    x, z = 4e-3 * np.sin(2 * np.pi * 10 * t), 3e-3 * np.cos(2 * np.pi * 10 * t)
    acc = rng.normal(0, 0.5, (n, 3)) + np.column_stack([-(2 * np.pi * 10) ** 2 * x, 0 * t,
                                                         -(2 * np.pi * 10) ** 2 * z])
    rpm = np.where(t > 0.5, 600.0, np.nan)
    return t, acc, x, z, rpm


def test_measurement_recording(tmp_path):
    t, acc, x, z, rpm = _measurement()
    truth = dict(t=t, x=x + 1e-4, z=z, rpm=np.full_like(t, 600.0))
    twin_pred = dict(t=t[::4], x=x[::4], rpm=np.full(len(t[::4]), 590.0))
    path = record_measurement(tmp_path / "m.rrd", t, acc, acc * 0.5, x, z, rpm, truth=truth,
                              twin_prediction=twin_pred)
    assert verify(path)[0] == 0
    r = RecordingReader(path)
    assert {f"/acc/{a}/{k}" for a in "xyz" for k in ("raw", "filtered")} <= r.entities
    assert {"/displacement/x/estimate", "/displacement/x/truth", "/displacement/x/twin", "/displacement/z/truth",
            "/spin/estimate", "/spin/truth", "/spin/twin", "/report"} <= r.entities
    assert "/displacement/z/twin" not in r.entities  # the twin prediction had no z
    tt, ax = r.series("acc/x/raw", "time")
    np.testing.assert_allclose(tt, t, rtol=0, atol=TIME_TOL_S)
    np.testing.assert_array_equal(ax, acc[:, 0])
    np.testing.assert_array_equal(r.series("displacement/x/estimate", "time")[1], x * 1e3)
    spin = r.series("spin/estimate", "time")[1]
    assert np.isnan(spin[t <= 0.5]).all() and (spin[t > 0.5] == 600.0).all()  # NaN kept where invalid
    assert len(r.series("spin/twin", "time")[0]) == len(t[::4])
    text = r.text()
    assert "| RMS x estimate - truth [mm] | 0.1 |" in text and "| RMS rpm estimate - twin [rpm] | 10 |" in text
    assert f"| valid rpm estimates | {int((t > 0.5).sum())} |" in text
    assert _titled(r, "Acceleration x [m/s²]", "Displacement x [mm]", "Drum speed [rpm]", "Report")


def test_measurement_bad_input_writes_nothing(tmp_path):
    t, acc, x, z, rpm = _measurement(n=50)
    out = tmp_path / "m.rrd"
    with pytest.raises(InputError, match=r"acc_raw must have shape \(50, 3\)"):
        record_measurement(out, t, acc[:, :2], acc, x, z, rpm)
    with pytest.raises(InputError, match="t must hold at least 2 strictly increasing times"):
        record_measurement(out, t[::-1], acc, acc, x, z, rpm)
    with pytest.raises(InputError, match=r"truth\['x'\] must be a 1-D array of 50 samples"):
        record_measurement(out, t, acc, acc, x, z, rpm, truth=dict(t=t, x=x[:10]))
    with pytest.raises(InputError, match="must end in .rrd"):
        record_measurement(tmp_path / "m.txt", t, acc, acc, x, z, rpm)
    assert list(tmp_path.iterdir()) == []


def test_failed_recording_leaves_no_file(tmp_path, monkeypatch, run12, twin_model):
    import twin.recording.files as files

    def broken(tmp, path):
        raise RecordingError("simulated failure")
    monkeypatch.setattr(files, "_check_complete", broken)
    with pytest.raises(RecordingError):
        record_simulation(tmp_path / "s.rrd", twin_model, *run12)
    assert list(tmp_path.iterdir()) == []


def test_spawn_opens_the_finished_file(tmp_path, monkeypatch):
    import twin.recording.files as files
    calls = []
    monkeypatch.setattr(files.subprocess, "Popen", lambda argv, **kw: calls.append(argv))
    history, _, _ = _ga_inputs(n_gen=2)
    path = record_optimization(tmp_path / "o.rrd", history, spawn=True)
    assert calls == [[sys.executable, "-m", "rerun", str(path)]] and path.is_file()


# -- twin simulate --record ------------------------------------------------------------------------

def test_cli_simulate_record(tmp_path, capsys):
    rec, j = tmp_path / "s.rrd", tmp_path / "s.json"
    assert main(["simulate", "--duration", "3", "--transient", "0:1", "--steady", "2:3", "--record", str(rec),
                 "--json", str(j)]) == 0
    assert "recording written to" in capsys.readouterr().out
    assert verify(rec)[0] == 0
    result = json.loads(j.read_text())
    r = RecordingReader(rec)
    t, x = r.series("plots/displacement/x")
    assert len(t) == 601 and f"{result['metrics']['x_ss_amp_mm']:.6g}" in r.text()


def _cli(cli, monkeypatch, args, cwd):
    """twin simulate, a 2 s run, in cwd, through the CLI's main in this process: (status, stdout, stderr)."""
    monkeypatch.chdir(cwd)
    return cli("simulate", "--duration", "2", "--transient", "0:1", "--steady", "1:2", *args)


@pytest.mark.parametrize("record, text", [
    ("DIR", "is a directory, not a file"),
    ("missing/s.rrd", "directory 'missing' does not exist"),
    ("/proc/twin-test.rrd", "cannot write recording '/proc/twin-test.rrd'"),  # passes the check, fails to write
])
def test_cli_bad_record_path_keeps_json(record, text, tmp_path, cli, monkeypatch):
    if record.startswith("/proc") and not Path("/proc").is_dir():
        pytest.skip("no /proc")
    (tmp_path / "DIR").mkdir()
    rc, _, err = _cli(cli, monkeypatch, ["--record", record, "--json", "r.json"], tmp_path)
    assert rc == 2, err
    assert text in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert json.loads((tmp_path / "r.json").read_text())["status"] == "ok"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["DIR", "r.json"]


def test_cli_unwritable_record_path(tmp_path, cli, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
        rc, _, err = _cli(cli, monkeypatch, ["--record", "ro/s.rrd", "--json", "r.json"], tmp_path)
        assert rc == 2 and "is not writable" in err and len(err.strip().splitlines()) == 1
        assert (tmp_path / "r.json").is_file()
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("args, text", [
    (["--record", "DIR"], "is a directory, not a file"),  # no other output asked for: fails before simulating
    (["--record", "s.txt"], "must end in .rrd"),
    (["--spawn"], "--spawn needs --record PATH.rrd"),
])
def test_cli_record_errors_without_other_outputs(args, text, tmp_path, cli, monkeypatch):
    (tmp_path / "DIR").mkdir()
    rc, out, err = _cli(cli, monkeypatch, args, tmp_path)
    assert rc == 2 and text in err and len(err.strip().splitlines()) == 1
    assert out == ""  # nothing was simulated
    assert sorted(q.name for q in tmp_path.iterdir()) == ["DIR"]
