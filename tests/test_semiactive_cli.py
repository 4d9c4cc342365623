"""Every command on the shipped semi-active model: simulate (the law, its parameters and the damper
series), export and reload, optimize (law and passive genes together), sweep, envelope, load sets
and the recording."""

import json

import numpy as np

from twin.cli import main

MODEL = ["--model", "washer2d_semiactive"]


def test_simulate_says_the_law_and_writes_the_damper_series(tmp_path, capsys):
    j, c, x, rrd = tmp_path / "r.json", tmp_path / "t.csv", tmp_path / "m.xml", tmp_path / "r.rrd"
    assert main(["simulate", *MODEL, "--set", "c_hi=1700", "--json", str(j), "--csv", str(c), "--export", str(x),
                 "--record", str(rrd)]) == 0
    out = capsys.readouterr().out
    assert "control schedule on damper1, damper2: c_high=1700 N s/m  tau_s=0.015 s  on_rpm=40 rpm  off_rpm=250 rpm" in out
    assert "damper1: force up to" in out
    r = json.loads(j.read_text())
    law = r["control"]
    assert law["law"] == "schedule" and law["parameters"]["c_high"] == {"value": 1700.0, "unit": "N s/m"}
    s = law["series"]["damper1"]
    assert set(s) == {"u", "s", "c_Ns_per_m", "force_N", "power_W"} and len(s["u"]) == 2401
    assert max(s["c_Ns_per_m"]) > 1600 and min(s["c_Ns_per_m"]) == 308.6
    header = c.read_text().splitlines()[0].split(",")
    assert {"damper1_u", "damper1_s", "damper1_c_Ns_per_m", "damper2_power_W"} <= set(header)
    assert rrd.stat().st_size > 0
    # the export reruns the same run
    j2 = tmp_path / "again.json"
    assert main(["simulate", "--model", str(x), "--json", str(j2)]) == 0
    again = json.loads(j2.read_text())
    assert again["metrics"] == r["metrics"] and again["control"]["series"] == law["series"]


def test_optimize_sweep_envelope_and_loads_run_the_controlled_model(tmp_path, capsys):
    ga = tmp_path / "ga.json"
    assert main(["optimize", *MODEL, "--population", "4", "--generations", "1", "--seed", "3",
                 "--json", str(ga), "--quiet"]) == 0
    best = json.loads(ga.read_text())
    design = best["best"]["design"]
    assert {"c_hi", "on", "off", "k", "c"} <= set(design)
    out = tmp_path / "lhs.csv"
    assert main(["sweep", *MODEL, "--lhs", "4", "--seed", "1", "--out", str(out)]) == 0
    assert "c_hi" in out.read_text().splitlines()[0]
    assert main(["envelope", *MODEL, "--masses", "0.7", "--rpms", "900:900:100", "--quiet"]) == 0
    loads = tmp_path / "loads.json"
    assert main(["simulate", *MODEL, "--loads", "loads", "--json", str(loads)]) == 0
    cases = json.loads(loads.read_text())["cases"]
    assert len(cases) == 6 and all(np.isfinite(c["metrics"]["f3"]) for c in cases)


def test_the_shipped_feedback_model_runs(tmp_path, capsys):
    j = tmp_path / "fb.json"
    assert main(["simulate", "--model", "washer2d_feedback", "--design", "paper-f3", "--json", str(j)]) == 0
    out = capsys.readouterr().out
    assert "control amplitude on damper1, damper2: c_high=1200 N s/m  tau_s=0.015 s  on_mm=7 mm  off_mm=5 mm" in out
    series = json.loads(j.read_text())["control"]["series"]["damper2"]
    assert set(series["u"]) <= {0.0, 1.0}
