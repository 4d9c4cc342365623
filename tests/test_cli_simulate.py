"""twin simulate end to end, including its bad-input contract (one line, exit status 2)."""

import json
import subprocess
import sys

import pytest

from twin.cli import main

KEYS = {
    "design": {"k", "c", "xs", "zs", "xd", "zd"},
    "machine": {"group_mass_kg", "unbalance_mass_kg", "unbalance_radius_m", "unbalance_angle_rad",
                "machine_mass_kg", "friction"},
    "profile": {"kind", "rpm", "tau_s", "duration_s"},
    "metrics": {"x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm",
                "radial_max_mm", "span_st_m", "span_tr_m", "f1", "f2", "f3", "stepping_ok", "stepping_margin_N"},
}


def test_simulate_writes_json_csv_and_export(tmp_path, capsys):
    j, c, x = tmp_path / "r.json", tmp_path / "t.csv", tmp_path / "m.xml"
    rc = main(["simulate", "--design", "paper-f3", "--set", "k=5200", "--set", "unbalance_mass_kg=0.8",
               "--json", str(j), "--csv", str(c), "--export", str(x)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "x steady amplitude (mm)" in out
    r = json.loads(j.read_text())
    for key, fields in KEYS.items():
        assert fields <= set(r[key]), key
    assert r["status"] == "ok" and r["design"]["k"] == 5200 and r["machine"]["unbalance_mass_kg"] == 0.8
    header = c.read_text().splitlines()[0].split(",")
    assert header[:4] == ["t_s", "x_mm", "z_mm", "spin_rpm"] and "f_hor_N" in header
    assert len(c.read_text().splitlines()) == 1 + 2401
    # The exported model reproduces the run exactly.
    j2 = tmp_path / "r2.json"
    assert main(["simulate", "--model", str(x), "--json", str(j2)]) == 0
    r2 = json.loads(j2.read_text())
    assert r2["metrics"] == r["metrics"] and r2["design"] == r["design"]


def test_diverged_simulation_is_reported(tmp_path, capsys):
    j = tmp_path / "d.json"
    assert main(["simulate", "--set", "k=1e9", "--json", str(j)]) == 3
    r = json.loads(j.read_text())
    assert r["status"] == "diverged" and r["metrics"]["x_ss_amp_mm"] is None
    assert "diverged" in capsys.readouterr().out


BAD = [
    (["--set", "foo=1"], "unknown --set name 'foo'"),
    (["--set", "k=abc"], "--set k must be a number"),
    (["--set", "c=-3"], "design c = -3 makes damper1.damping negative"),
    (["--set", "group_mass_kg=0"], "group_mass_kg must be > 0"),
    (["--duration", "-1"], "--duration must be > 0"),
    (["--design", "best"], "unknown design preset 'best'"),
    (["--model", "missing.xml"], "model file 'missing.xml' not found"),
    (["--steady", "10:30"], "steady window 10.0:30.0 s ends after the run"),
    (["--machine", "nope.json"], "cannot read machine file"),
    (["--json", "/nonexistent-dir/r.json"], "does not exist"),
    (["--frobnicate"], "unrecognized arguments"),
]
# Through a real `python -m twin` process, once for each way out: an error twin raises (main prints
# it and returns 2) and one argparse raises (SystemExit 2). The rest run main in this process.
IN_A_PROCESS = ("unknown --set name 'foo'", "unrecognized arguments")


@pytest.mark.parametrize("argv, text", BAD)
def test_bad_input_is_one_line_and_status_2(argv, text, tmp_path, monkeypatch, cli):
    if text in IN_A_PROCESS:
        p = subprocess.run([sys.executable, "-m", "twin", "simulate", *argv], capture_output=True, text=True,
                           cwd=tmp_path)
        rc, err = p.returncode, p.stderr
    else:
        monkeypatch.chdir(tmp_path)
        rc, _, err = cli("simulate", *argv)
    assert rc == 2, err
    assert text in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_model_lacking_parts_names_them(tmp_path, cli):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='tub'><joint name='tub_x' type='slide'/>"
                   "<geom size='0.1' mass='1'/></body></worldbody></mujoco>")
    rc, _, err = cli("simulate", "--model", str(bad))
    assert rc == 2
    assert "missing body 'unbalance' (unbalance; found: tub)" in err
    assert "missing joint 'drum_spin' (drum joint; found: tub_x)" in err
    assert len(err.strip().splitlines()) == 1


def test_shipped_models_default_to_the_rig_machine_and_user_models_to_their_own(tmp_path):
    from twin.core.machine import Machine
    from twin.model.twin_model import default_model_path, models_dir

    rig = json.loads((models_dir() / "rig.json").read_text())
    j = tmp_path / "r.json"
    assert main(["simulate", "--json", str(j), "--duration", "6", "--transient", "0:3", "--steady", "4:6"]) == 0
    got = json.loads(j.read_text())["machine"]
    assert all(got[k] == v for k, v in rig.items() if not k.startswith("_") and k in got)
    assert main(["simulate", "--machine", "model", "--json", str(j), "--duration", "6", "--transient", "0:3",
                 "--steady", "4:6"]) == 0
    assert json.loads(j.read_text())["machine"] == Machine().as_dict()
    user = tmp_path / "mine.xml"
    user.write_text(default_model_path().read_text())
    assert main(["simulate", "--model", str(user), "--json", str(j), "--duration", "6", "--transient", "0:3",
                 "--steady", "4:6"]) == 0
    assert json.loads(j.read_text())["machine"] == Machine().as_dict()
