"""Every output writes what ran: an export from any command that has one, simulated again, equals
the run that wrote it (gravity, step, integrator, solref, machine and design); a run in which no
design ran cleanly ends with one line counting the statuses (exit 3) and names no best design."""

import json

import pytest

from twin.cli import main
from twin.model.twin_model import models_dir

SHORT = ["--duration", "3", "--transient", "0:2", "--steady", "2:3", "--rpm", "600", "--tau", "0.6"]


def friction_model(tmp_path):
    """washer2d with a friction damper: at RK4 5 ms its half-step repeat disagrees (step_not_converged)."""
    xml = (models_dir() / "washer2d.xml").read_text()
    old = '<spatial name="damper1" stiffness="0" damping="308.6"'
    assert old in xml
    path = tmp_path / "friction.xml"
    path.write_text(xml.replace(old, old + ' frictionloss="40" solreffriction="0.002 1"', 1))
    return str(path)


@pytest.mark.parametrize("command", [
    ["simulate", "--set", "k=5200"],
    ["optimize", "--fitness", "f3", "--population", "4", "--generations", "1", "--seed", "2", "--quiet"],
])
def test_an_export_runs_what_ran(command, tmp_path):
    """Run options other than the model's (gravity on, another step and integrator) are in the export."""
    j, x, j2 = tmp_path / "r.json", tmp_path / "m.xml", tmp_path / "r2.json"
    run = ["--machine", "model", "--gravity", "--dt", "0.0025", "--integrator", "rk4"]
    assert main(command + run + SHORT + ["--json", str(j), "--export", str(x)]) == 0
    text = x.read_text()
    assert 'gravity="0.0 0.0 -9.81"' in text and 'timestep="0.0025"' in text and "integrator=\"RK4\"" in text
    r = json.loads(j.read_text())
    assert main(["simulate", "--model", str(x), "--machine", "model"] + SHORT + ["--json", str(j2)]) == 0
    again = json.loads(j2.read_text())["metrics"]
    assert again == (r["best"]["metrics"] if command[0] == "optimize" else r["metrics"])


def test_an_optimisation_where_every_design_is_dead_names_no_best(tmp_path, capsys):
    x, j = tmp_path / "best.xml", tmp_path / "ga.json"
    rc = main(["optimize", "--model", friction_model(tmp_path), "--machine", "model", "--fitness", "f3",
               "--population", "4", "--generations", "1", "--seed", "1", "--quiet", "--export", str(x),
               "--json", str(j)] + SHORT)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3
    assert err[-1].startswith("twin optimize: no design ran cleanly (") and "step_not_converged" in err[-1]
    assert not x.exists() and not j.exists()


def test_a_sweep_counts_each_status_by_name_and_an_all_dead_one_exits_3(tmp_path, capsys):
    grid = tmp_path / "grid.toml"
    grid.write_text("[k]\nlevels = [5000, 6000]\n")
    rc = main(["sweep", "--model", friction_model(tmp_path), "--machine", "model", "--grid", str(grid),
               "--no-progress", "--top", "3"] + SHORT)
    out, err = capsys.readouterr()
    assert rc == 3
    assert "2 step_not_converged" in out and "diverged" not in out
    assert err.strip().splitlines()[-1].startswith("twin sweep: no design ran cleanly (2 step_not_converged)")


def test_a_space_the_machine_cannot_run_is_refused_before_the_first_generation(tmp_path, capsys):
    space = tmp_path / "cw.toml"
    space.write_text("[cw]\nlow = 1\nhigh = 40\n")  # beyond the declared 1 .. 10 kg: on purpose
    rc = main(["optimize", "--model", "washer2d_sidemotor", "--space", str(space), "--population", "8",
               "--generations", "1", "--quiet", "--beyond-declared"] + SHORT)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "(cw = 40): group_mass_kg 45.0 kg is not more than" in err


@pytest.mark.parametrize("table, named", [("low = 5000\nhigh = 7000\nn = 4.7", "n must be an integer >= 2"),
                                          ("levels = [true, 5000]", "levels must be a finite number")])
@pytest.mark.parametrize("command", ["optimize", "sweep"])
def test_optimize_and_sweep_read_an_axis_table_alike(command, table, named, tmp_path, capsys):
    f = tmp_path / "axis.toml"
    f.write_text(f"[k]\n{table}\n")
    args = ["--space", str(f), "--population", "4", "--generations", "1", "--quiet"] if command == "optimize" \
        else ["--grid", str(f), "--top", "1", "--no-progress"]
    assert main([command] + args + SHORT) == 2
    assert named in capsys.readouterr().err


def test_a_sweep_resumed_after_an_included_file_changed_is_refused(tmp_path, capsys):
    import shutil
    from pathlib import Path

    data = Path(__file__).parent / "data" / "mjcf"
    shutil.copy(data / "include.xml", tmp_path / "m.xml")
    shutil.copytree(data / "parts", tmp_path / "parts")
    grid, out = tmp_path / "grid.toml", tmp_path / "rows.csv"
    grid.write_text("[k_r]\nlevels = [5000, 6000]\n")
    args = ["sweep", "--model", str(tmp_path / "m.xml"), "--grid", str(grid), "--out", str(out), "--no-progress"]
    assert main(args + SHORT) == 0
    part = tmp_path / "parts" / "suspension.xml"
    part.write_text(part.read_text().replace('damping="30"', 'damping="31"'))
    capsys.readouterr()
    assert main(args + SHORT) == 2
    assert "holds a sweep with a different model" in capsys.readouterr().err


def test_a_calibration_whose_every_scan_run_is_dead_exits_3(tmp_path, capsys):
    target = tmp_path / "t.json"
    target.write_text(json.dumps({"x_tr_max_mm": 5.0, "z_tr_max_mm": 6.0, "x_ss_amp_mm": 3.0, "z_ss_amp_mm": 3.0}))
    rc = main(["calibrate", "--target", str(target), "--machine", "model", "--starts", "1", "--max-nfev", "1",
               "--integrator", "euler", "--dt", "0.03", "--check-step", "never"] + SHORT)  # every run blows up
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3 and err[-1].startswith("twin calibrate: diverged: no run of the start scan ran cleanly (216 diverged)")


def test_the_api_and_the_cli_measure_a_run_alike(tmp_path):
    """The default windows (the run's last 2 s) and machine (rig on the paper's models) are the
    library's: a 20 s run measures the same through both."""
    from twin import SpinProfile, default_machine, evaluate, load_model

    j = tmp_path / "r.json"
    assert main(["simulate", "--duration", "20", "--json", str(j)]) == 0
    twin = load_model()
    got = evaluate(twin, [twin.design], default_machine(twin), SpinProfile(duration_s=20.0))[0]
    cli = json.loads(j.read_text())["metrics"]
    assert got.x_ss_amp_mm == cli["x_ss_amp_mm"] and got.f3 == cli["f3"]


def test_a_step_not_converged_suggests_a_step_inside_the_envelope():
    """The setting a refusal suggests runs inside the validated envelope (no half-step repeat needed)."""
    import re

    from twin import SimOptions, SpinProfile, load_model, simulate

    twin = load_model()
    profile = SpinProfile(rpm=600, tau_s=0.6, duration_s=3.0)
    tr = simulate(twin, profile=profile, options=SimOptions(integrator="implicitfast", timestep_s=0.0025,
                                                            gravity=True))[0]
    assert tr.status == "step_not_converged"
    dt = float(re.search(r"use the rk4 integrator at a timestep <= ([0-9.e-]+) s \(validated\)", tr.message)[1])
    ok = simulate(twin, profile=profile, options=SimOptions(integrator="rk4", timestep_s=dt, gravity=True))[0]
    assert ok.ok and ok.step_check is None
