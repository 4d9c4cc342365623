"""Calibration: recovers a machine the twin itself made, batches every round, ships machines that
beat the paper's own model, and rejects bad targets with one line and exit status 2."""

import json

import pytest

from twin import SpinProfile, Windows, evaluate
from twin.studies import calibrate as cal
from twin.cli import main
from twin.core.design import preset
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.model.twin_model import models_dir

# A short run keeps the tests fast; any windows work for a synthetic target made the same way.
PROFILE = SpinProfile(duration_s=6.0)
WINDOWS = Windows(transient=(0.0, 3.0), steady=(5.0, 6.0))
SHORT = ["--duration", "6", "--transient", "0:3", "--steady", "5:6"]


def synthetic_target(twin, machine, profile=PROFILE):
    m = evaluate(twin, [preset("paper")], [machine], profile, WINDOWS)[0]
    return cal.Target({k: getattr(m, k) for k in cal.TABLE2_KEYS}, "synthetic")


def assert_recovered(got: Machine, truth: Machine):
    # The bar: within 1 %; the angle within 0.01 rad (1 % of a radian).
    assert got.group_mass_kg == pytest.approx(truth.group_mass_kg, rel=0.01)
    assert got.unbalance_mass_kg == pytest.approx(truth.unbalance_mass_kg, rel=0.01)
    assert abs(got.unbalance_angle_rad - truth.unbalance_angle_rad) < 0.01


def test_cli_recovers_a_synthetic_machine_and_the_file_drives_simulate(twin_model, tmp_path, capsys):
    truth = twin_model.machine.replace(group_mass_kg=32.0, unbalance_mass_kg=0.65, unbalance_angle_rad=1.1,
                                       machine_mass_kg=62.0)
    target = synthetic_target(twin_model, truth)
    tfile, out, res = tmp_path / "target.json", tmp_path / "machine.json", tmp_path / "fit.json"
    tfile.write_text(json.dumps(target.values))
    assert main(["calibrate", "--target", str(tfile), *SHORT, "--starts", "2", "--out", str(out),
                 "--json", str(res)]) == 0
    assert "x transient max (mm)" in capsys.readouterr().out
    fitted = Machine.load(out)
    assert_recovered(fitted, truth)
    assert fitted.machine_mass_kg == pytest.approx(62.0, rel=0.01)  # the cabinet (30 kg) is kept
    data = json.loads(out.read_text())
    assert data["_source"].startswith("twin calibrate --target") and "--out" in data["_source"]
    r = json.loads(res.read_text())
    assert max(abs(e["relative_error"]) for e in r["entries"]) < 1e-6
    # The machine file works with --machine: simulate reproduces the fitted values.
    sim = tmp_path / "sim.json"
    assert main(["simulate", "--design", "paper", "--machine", str(out), *SHORT, "--json", str(sim)]) == 0
    metrics = json.loads(sim.read_text())["metrics"]
    for e in r["entries"]:
        assert metrics[e["key"]] == pytest.approx(e["twin_mm"], rel=1e-9)


def test_fit_tau_recovers_the_ramp_time_constant(twin_model):
    truth = twin_model.machine.replace(group_mass_kg=36.0, unbalance_mass_kg=0.7, unbalance_angle_rad=2.0)
    target = synthetic_target(twin_model, truth, PROFILE.replace(tau_s=1.3))
    start = {"group_mass_kg": 38.0, "unbalance_mass_kg": 0.75, "unbalance_angle_rad": 1.85, "tau_s": 1.5}
    fit = cal.calibrate(twin_model, target, machine=twin_model.machine, profile=PROFILE, windows=WINDOWS,
                        fit_tau=True, starts=[start])
    assert_recovered(fit.machine, truth)
    assert fit.tau_s == pytest.approx(1.3, rel=0.01)


def test_every_round_is_one_batched_evaluation(twin_model, monkeypatch):
    calls = []
    real = cal.evaluate

    def counting(twin, designs, machines, *args, **kw):
        calls.append(len(machines))
        return real(twin, designs, machines, *args, **kw)

    monkeypatch.setattr(cal, "evaluate", counting)
    truth = twin_model.machine.replace(group_mass_kg=30.0, unbalance_mass_kg=0.6, unbalance_angle_rad=0.5)
    target = synthetic_target(twin_model, truth)
    calls.clear()
    starts = [{"group_mass_kg": m, "unbalance_mass_kg": 0.62, "unbalance_angle_rad": a}
              for m, a in ((31.0, 0.4), (28.0, 0.7), (33.0, 0.6))]
    fit = cal.calibrate(twin_model, target, profile=PROFILE, windows=WINDOWS, starts=starts, max_nfev=4)
    evaluations = sum(s.nfev + s.njev for s in fit.starts)
    assert len(calls) == fit.rounds + 1  # the rounds, then the final report of the best fit
    assert fit.rounds < evaluations  # the starts share rounds
    assert max(calls) >= 3 * 2 * 3  # three starts' Jacobians (2 points x 3 parameters) in one call
    assert sum(calls) == fit.simulations


def test_shipped_rig_machine_beats_the_papers_model(twin_model):
    """The issue's bar: every entry closer to the measurement than the paper's simulation, within 10 %."""
    rig = Machine.load(models_dir() / "rig.json")
    m = evaluate(twin_model, [preset("paper")], [rig])[0]
    meas, paper = cal.TABLE2["rig"], cal.TABLE2["paper-sim"]
    for k in cal.TABLE2_KEYS:
        err = abs(getattr(m, k) - meas[k])
        assert err < abs(paper[k] - meas[k]), k
        assert err <= 0.10 * abs(meas[k]), k
    data = json.loads((models_dir() / "rig.json").read_text())
    assert data["_source"].startswith("twin calibrate --target rig")
    assert json.loads((models_dir() / "paper-sim.json").read_text())["_source"].startswith(
        "twin calibrate --target paper-sim")


def test_target_files(tmp_path):
    assert cal.load_target("rig").values["x_tr_min_mm"] == -9.0  # signed, "9 (below 0)"
    f = tmp_path / "t.json"
    f.write_text(json.dumps({"x_ss_amp_mm": 5.0, "_comment": "steady only"}))
    assert cal.load_target(str(f)).keys == ("x_ss_amp_mm",)
    # A `twin estimate/simulate --json` output: the Table-2 keys of its metrics, others ignored.
    f.write_text(json.dumps({"metrics": {"x_tr_max_mm": 8.0, "z_ss_amp_mm": 5.0, "f1": 90.0, "span_st_m": 0.02}}))
    assert cal.load_target(str(f)).values == {"x_tr_max_mm": 8.0, "z_ss_amp_mm": 5.0}


@pytest.mark.parametrize("content, text", [
    ({"x_tr_max": 8.9}, "unknown target key(s) ['x_tr_max']"),
    ({"x_tr_max_mm": "8.9"}, "target x_tr_max_mm must be a finite number"),
    ({"x_tr_max_mm": None}, "target x_tr_max_mm must be a finite number, got null"),
    ({"x_tr_min_mm": 9.0}, "x_tr_min_mm must be negative"),
    ({"x_ss_amp_mm": -5.8}, "x_ss_amp_mm must be > 0"),
    ({}, "target must be a non-empty object"),
    ({"metrics": {"x_tr_max_mm": 8.0, "wobble": 1}}, "unknown metric key(s) ['wobble']"),
    ([1, 2], "must hold a JSON object"),
    ("{not json", "is not valid JSON"),
])
def test_bad_target_is_one_line_exit_2(tmp_path, capsys, content, text):
    f = tmp_path / "bad.json"
    f.write_text(content if isinstance(content, str) else json.dumps(content))
    assert main(["calibrate", "--target", str(f)]) == 2
    err = capsys.readouterr().err
    assert text in err and err.count("\n") == 1


@pytest.mark.parametrize("argv, text", [
    (["--target", "lab"], "--target 'lab' is neither rig nor paper-sim nor an existing JSON file"),
    (["--target", "rig", "--starts", "0"], "--starts must be >= 1"),
    (["--target", "rig", "--set", "unbalance_radius_m=-0.2"], "unbalance_radius_m must be > 0"),
    (["--target", "rig", "--fit-tau", "--tau", "30", "--steady", "10:12"], "--tau 30.0 is outside the fitted range"),
    (["--target", "rig", "--out", "/nonexistent-dir/m.json"], "does not exist"),
])
def test_bad_options_are_one_line_exit_2(capsys, argv, text):
    assert main(["calibrate", *argv]) == 2
    err = capsys.readouterr().err
    assert text in err and err.count("\n") == 1


def test_start_outside_the_physical_range_is_refused(twin_model):
    start = {"group_mass_kg": 500.0, "unbalance_mass_kg": 0.7, "unbalance_angle_rad": 0.0}
    with pytest.raises(InputError, match="group_mass_kg = 500.0 is outside its physical range"):
        cal.calibrate(twin_model, cal.load_target("rig"), starts=[start])


def test_per_pair_profiles_equal_separate_runs(twin_model):
    """The --fit-tau batches give each run its own ramp (simulation.profiles_for)."""
    a, b = PROFILE, PROFILE.replace(tau_s=1.1)
    together = evaluate(twin_model, [preset("paper")], twin_model.machine, [a, b], WINDOWS)
    for p, got in zip((a, b), together):
        assert got.as_dict() == evaluate(twin_model, [preset("paper")], twin_model.machine, p, WINDOWS)[0].as_dict()
    assert together[0].x_tr_max_mm != together[1].x_tr_max_mm
    with pytest.raises(InputError, match="must share duration_s"):
        evaluate(twin_model, [preset("paper")] * 2, twin_model.machine, [a, a.replace(duration_s=5.0)], WINDOWS)


def test_a_declared_design_variable_is_fitted_beside_the_machine():
    """A model's own variable (here its dampers' damping, declared with bounds) is recovered with
    the machine from a target the twin made, within the bounds it declares."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from planar_models import Layout, Link

    from twin import TwinModel

    custom = ('<text name="twin:variables" data="c"/><text name="twin:var:c" data="d_r.damping d_l.damping"/>'
              '<numeric name="twin:bounds:c" data="150 450"/>')
    links = (Link("s_r", (0.1, 0.26), (0.075, 0.19), k=6000), Link("s_l", (-0.12, 0.25), (-0.09, 0.12), k=8500),
             Link("d_r", (0.12, -0.26), (0.05, -0.21), c=300), Link("d_l", (-0.1, -0.25), (-0.1, -0.18), c=300))
    twin = TwinModel(Layout(tub_m=34.288, links=links, custom=custom).xml(), "asym.xml")
    truth_design = twin.design.replace(c=240.0)
    truth = twin.machine.replace(group_mass_kg=38.0, unbalance_mass_kg=0.65, unbalance_angle_rad=1.1)
    m = evaluate(twin, [truth_design], [truth], PROFILE, WINDOWS)[0]
    target = cal.Target({k: getattr(m, k) for k in cal.TABLE2_KEYS}, "synthetic")
    fit = cal.calibrate(twin, target, twin.design, twin.machine, PROFILE, WINDOWS, starts=2, fit_design=("c",))
    assert fit.fit_design == ("c",) and fit.design["c"] == pytest.approx(240.0, rel=0.01)
    assert_recovered(fit.machine, truth)
    assert fit.fitted()["c"] == fit.design["c"]
    with pytest.raises(InputError, match="`fit_design` 'k' is not a variable of this model"):
        cal.calibrate(twin, target, twin.design, twin.machine, PROFILE, WINDOWS, starts=1, fit_design=("k",))
