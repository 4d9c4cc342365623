"""twin inspect, and every command on every shipped model."""

import json

import pytest

from twin.cli import main
from twin.model.twin_model import MODELS

SHORT = ["--duration", "3", "--tau", "0.6", "--transient", "0:1.5", "--steady", "2:3"]


@pytest.mark.parametrize("model", MODELS)
def test_inspect_describes_each_shipped_model(model, tmp_path, capsys):
    j = tmp_path / "r.json"
    assert main(["inspect", model, "--json", str(j)]) == 0
    out = capsys.readouterr().out
    assert "meets the twin contract" in out and "design variables (" in out and "critical rpm" in out
    r = json.loads(j.read_text())
    assert r["ok"] and len(r["elements"]) in (4, 8) and r["modes"]
    assert r["masses_kg"]["group"] == pytest.approx(45 if model == "washer2d_sidemotor" else 40)
    assert all(m["natural_hz"] >= 0 for m in r["modes"])


def test_inspect_reports_every_problem_and_exits_2(tmp_path, cli):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><custom><numeric name='twin:bounds:k' data='9 1'/></custom><worldbody>"
                   "<body name='tub'><joint name='tub_x' type='slide'/><geom size='0.1' mass='1'/></body>"
                   "</worldbody></mujoco>")
    rc, _, err = cli("inspect", str(bad))
    assert rc == 2 and "Traceback" not in err
    for part in ("missing body 'unbalance'", "missing body 'cabinet'", "missing joint 'drum_spin'",
                 "missing actuator 'spin'", "missing spring tendon(s)", "missing damper tendon(s)",
                 "bounds must be two numbers low < high"):
        assert part in err
    assert "(7 problems)" in err


@pytest.mark.parametrize("model", MODELS)
def test_every_command_runs_on_every_shipped_model(model, tmp_path, capsys):
    m = ["--model", model]
    assert main(["simulate", *m, *SHORT, "--json", str(tmp_path / "s.json")]) == 0
    assert main(["optimize", *m, *SHORT, "--population", "4", "--generations", "1", "--quiet"]) == 0
    assert main(["sweep", *m, *SHORT, "--lhs", "2", "--seed", "1", "--out", str(tmp_path / "sw.csv")]) == 0
    assert main(["sensitivity", *m, *SHORT, "--steps", "10", "--csv", str(tmp_path / "se.csv"),
                 "--png", str(tmp_path / "se.png")]) == 0
    assert main(["modes", *m]) == 0
    rec = tmp_path / "rec.csv"
    assert main(["synth", str(rec), *m]) == 0
    assert main(["estimate", str(rec), "--json", str(tmp_path / "e.json")]) == 0
    assert main(["validate", str(rec), *m, "--json", str(tmp_path / "v.json")]) == 0
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["status"] == "ok" and s["metrics"]["x_ss_amp_mm"] > 0
