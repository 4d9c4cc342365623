"""Robust design: the plateau profile and profile genes, spin-up time, the motor torque limit, load sets."""

import json
import math

import numpy as np
import pytest

from twin import Machine, SpinProfile, SimOptions, Windows, compute_metrics, evaluate, load_model, simulate
from twin.core.design import PRESETS
from twin.core.errors import InputError
from twin.core.profiles import RPM

T = np.linspace(-0.1, 12.0, 4001)


# -- the spin profile -----------------------------------------------------------------------------------------
def test_a_plain_ramp_written_with_plateau_variables_is_todays_ramp_bit_for_bit():
    todays = 900 * RPM * -np.expm1(-np.maximum(T, 0.0) / 1.8)  # the paper's eq. 3 as profiles.py computes it
    todays_rate = 900 * RPM / 1.8 * np.exp(-np.maximum(T, 0.0) / 1.8)
    for p in (SpinProfile(rpm=900, tau_s=1.8), SpinProfile(rpm=900, tau_s=1.8, plateau_rpm=300, plateau_s=0.0)):
        assert np.array_equal(p.omega(T), todays) and np.array_equal(p.domega(T), todays_rate)
    up = SpinProfile(kind="updown", rpm=900, duration_s=20)
    assert np.array_equal(up.omega(T), up.replace(plateau_rpm=500, plateau_s=0.0).omega(T))


def test_the_plateau_holds_then_ramps_on_with_a_continuous_command_and_its_exact_derivative():
    p = SpinProfile(rpm=1200, tau_s=0.8, plateau_rpm=400, plateau_s=5.0)
    t = np.linspace(0, 12, 240001)
    w = p.omega(t)
    assert abs(w[t.searchsorted(4.99)] / RPM - 400) < 1.0  # held at the plateau before the switch
    assert abs(w[-1] / RPM - 1200) < 0.5 and np.all(np.diff(w) >= 0)
    assert np.max(np.abs(np.diff(w))) < 1e-3 * 1200 * RPM  # no jump at the switch
    mid = 0.5 * (t[1:] + t[:-1])
    assert np.allclose(np.diff(w) / np.diff(t), p.domega(mid), rtol=1e-4, atol=1e-3)
    same = SpinProfile(rpm=900, tau_s=1.8, plateau_rpm=900, plateau_s=4.0)  # a plateau at the top is the ramp
    assert np.allclose(same.omega(T), SpinProfile(rpm=900, tau_s=1.8).omega(T), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("kw, text", [
    ({"plateau_rpm": 1000.0, "plateau_s": 2.0}, "plateau_rpm must lie in [0, rpm = 900]"),
    ({"plateau_rpm": 300.0, "plateau_s": 12.0}, "plateau_s must lie in [0, 12)"),
    ({"plateau_s": 2.0}, "needs a plateau speed"),
])
def test_bad_plateaus_are_refused(kw, text):
    with pytest.raises(InputError, match=text.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        SpinProfile(rpm=900, **kw)


# -- spin-up time and the motor torque limit -------------------------------------------------------------------
@pytest.fixture(scope="module")
def twin2d():
    return load_model()


def test_spin_up_time_is_when_the_command_and_the_drum_reach_95_percent(twin2d):
    m = compute_metrics(simulate(twin2d, twin2d.design, twin2d.machine, SpinProfile(rpm=900, tau_s=1.8))[0])
    assert m.spin_up_command_s == pytest.approx(1.8 * math.log(20), abs=1e-5)  # 1 - exp(-t/tau) = 0.95
    assert m.spin_up_command_s <= m.spin_up_s < m.spin_up_command_s + 0.05
    plateau = compute_metrics(simulate(twin2d, twin2d.design, twin2d.machine,
                                       SpinProfile(rpm=900, tau_s=1.0, plateau_rpm=300, plateau_s=3.0))[0])
    assert plateau.spin_up_command_s == pytest.approx(3.0 + math.log((900 - 300 * (1 - math.exp(-3))) / 45),
                                                      abs=1e-5)


def test_a_profile_the_motor_cannot_follow_is_reported_not_tracked(twin2d):
    """The paper's ramp needs I N / tau = 18 N m at the start; the limit becomes the actuator's forcerange."""
    free, strong, weak = (twin2d.machine.replace(**kw) for kw in ({}, {"motor_torque_limit_Nm": 1e6},
                                                                   {"motor_torque_limit_Nm": 12.0}))
    runs = simulate(twin2d, twin2d.design, [free, strong, weak], SpinProfile())
    assert runs[0].ok and runs[1].ok and np.array_equal(runs[0].x, runs[1].x)  # a limit never reached changes nothing
    assert runs[2].status == "speed_not_reached" and "torque limit is 12 N m" in runs[2].message
    model = twin2d.compile(twin2d.design, weak)
    assert model.actuator_forcelimited[0] and list(model.actuator_forcerange[0]) == [-12.0, 12.0]
    slow = SpinProfile(tau_s=3.0)  # I N / tau = 10.8 N m: within the limit
    assert simulate(twin2d, twin2d.design, weak, slow)[0].ok


def test_the_torque_limit_round_trips_through_the_xml_and_bad_limits_are_refused(twin2d, tmp_path, cli):
    from twin.model.twin_model import TwinModel

    weak = twin2d.machine.replace(motor_torque_limit_Nm=12.345678901234)
    again = TwinModel(twin2d.export_xml(twin2d.design, weak), "exported")
    assert again.machine.motor_torque_limit_Nm == weak.motor_torque_limit_Nm
    assert twin2d.machine.motor_torque_limit_Nm == math.inf and "motor_torque_limit_Nm" not in twin2d.machine.as_dict()
    for bad in (0.0, -3.0):
        with pytest.raises(InputError, match="motor_torque_limit_Nm must be > 0"):
            Machine(motor_torque_limit_Nm=bad)
    rc, _, err = cli("simulate", "--set", "motor_torque_limit_Nm=0")
    assert rc == 2 and "motor_torque_limit_Nm must be > 0" in err and len(err.splitlines()) == 1


# -- load sets ---------------------------------------------------------------------------------------------------
from twin.evaluation import loads as loads_mod  # noqa: E402
from twin.evaluation.designs import DesignEvaluator as Evaluator  # noqa: E402
from twin.evaluation.loads import evaluate_loads  # noqa: E402

SHORT = SpinProfile(rpm=900, tau_s=0.6, duration_s=6.0)  # steady by 4 s: short runs for the tests
WINDOWS = Windows(transient=(0.0, 3.0), steady=(4.0, 6.0))
CASES = {"case": [{"name": "nominal", "unbalance_mass_kg": 0.712},
                  {"name": "fast", "unbalance_mass_kg": 0.712, "rpm": 1200},
                  {"name": "light", "unbalance_mass_kg": 0.3, "weight": 2.0}]}


@pytest.fixture(scope="module")
def rig(twin2d):
    from twin.cli.common import default_machine

    return default_machine(twin2d, None)


def test_worst_is_the_minimum_of_the_cases_simulated_one_by_one_and_mean_their_weighted_mean(twin2d, rig):
    ls = loads_mod.from_dict(CASES)
    design = PRESETS["paper"]
    worst, mean = (evaluate_loads(twin2d, [design], ls, rig, SHORT, WINDOWS, how=h)[0] for h in ("worst", "mean"))
    alone = [evaluate(twin2d, [design], c.machine_for(rig), c.profile_for(SHORT), WINDOWS)[0] for c in ls.cases]
    assert [m.as_dict() for m in worst.metrics] == [m.as_dict() for m in alone]  # batched == one by one
    for f in ("f1", "f2", "f3"):
        assert worst.fitness(f) == min(m.fitness(f) for m in alone)
        assert mean.fitness(f) == pytest.approx((alone[0].fitness(f) + alone[1].fitness(f) + 2 * alone[2].fitness(f))
                                                / 4, rel=1e-15)
    assert worst.stepping_margin_N == min(m.stepping_margin_N for m in alone) and worst.worst_case() == "nominal"


def test_a_design_that_steps_in_one_case_only_is_dead(twin2d, rig):
    ls = loads_mod.from_dict(CASES)
    r = evaluate_loads(twin2d, [PRESETS["paper-f3"]], ls, rig, SHORT, WINDOWS)[0]
    assert [m.stepping_ok for m in r.metrics] == [True, False, True] and all(m.status == "ok" for m in r.metrics)
    assert r.dead_cases == ("fast",) and not r.stepping_ok and r.status == "ok"
    assert r.fitness("f3") == 0.0 and r.metrics[0].fitness("f3") > 80
    mean = evaluate_loads(twin2d, [PRESETS["paper-f3"]], ls, rig, SHORT, WINDOWS, how="mean")[0]
    assert mean.fitness("f3") == 0.0


def test_a_one_case_load_set_reproduces_todays_optimize_bit_for_bit(twin2d, rig):
    from twin.core import space as space_mod
    from twin.studies.optimize import GASettings, optimize

    settings = GASettings(population=6, generations=3, seed=5)
    space = space_mod.paper()
    plain = optimize(twin2d, space, settings, rig, SHORT, WINDOWS)
    for case in ({"name": "only"}, {"name": "same", "unbalance_mass_kg": rig.unbalance_mass_kg, "weight": 3.0}):
        ev = Evaluator(twin2d, rig, SHORT, WINDOWS, SimOptions(), loads=loads_mod.from_dict({"case": [case]}))
        one = optimize(twin2d, space, settings, rig, SHORT, WINDOWS, evaluator=ev)
        assert one.best_design == plain.best_design and one.best_fitness == plain.best_fitness
        assert [g.as_dict() for g in one.history] == [g.as_dict() for g in plain.history]
        assert one.as_dict()["best"]["metrics"]["f3"] == plain.best_metrics.f3
        assert one.as_dict()["best"]["cases"][0]["metrics"] == plain.best_metrics.as_dict()


def test_a_plain_ramp_written_as_profile_genes_reproduces_todays_run(twin2d, rig):
    from twin.core import profile_space
    from twin.core import space as space_mod

    genes = profile_space.parse_genes("tau_s=0.5:3,plateau_rpm=0:800,plateau_s=0:3,rpm=800:1000", SHORT.duration_s)
    space = profile_space.extend(space_mod.paper(), genes, SHORT)
    design = space.base.replace(**{"profile.tau_s": 0.6, "profile.plateau_rpm": 300.0, "profile.plateau_s": 0.0,
                                   "profile.rpm": 900.0})
    got = Evaluator(twin2d, rig, SHORT.replace(tau_s=2.0), WINDOWS, SimOptions())([design])[0]
    want = evaluate(twin2d, [PRESETS["paper"]], rig, SHORT, WINDOWS)[0]
    assert got.as_dict() == want.as_dict()
    # a proposed profile still ramping over the steady window is dead, not measured
    slow = design.replace(**{"profile.tau_s": 3.0})
    assert Evaluator(twin2d, rig, SHORT, WINDOWS, SimOptions())([slow])[0].status == loads_mod.NOT_STEADY


def test_a_load_set_sweep_and_optimize_keep_every_case(twin2d, tmp_path):
    from twin.cli import main
    from twin.studies.sweep import read_results

    f = tmp_path / "two.toml"
    f.write_text('[[case]]\nname = "nominal"\n\n[[case]]\nname = "fast"\nrpm = 1200\nweight = 0.5\n')
    short = ["--tau", "0.6", "--duration", "6", "--transient", "0:3", "--steady", "4:6", "--machine", "model"]
    d = tmp_path / "d.csv"
    d.write_text("k,c,xs,zs,xd,zd\n6155,308.6,0.075,0.19,0.075,0.205\n5000,364.29,0.0729,0.1717,0.0871,0.1459\n")
    out = tmp_path / "s.csv"
    assert main(["sweep", "--designs", str(d), "--loads", str(f), "--out", str(out), "--no-progress", *short]) == 0
    cols = read_results(out)
    for i, name in enumerate(("paper", "paper-f3")):
        per = [cols[f"f3@{n}"][i] for n in ("nominal", "fast")]
        assert cols["f3"][i] == min(per)
        assert cols["stepping_margin_N"][i] == min(cols[f"stepping_margin_N@{n}"][i] for n in ("nominal", "fast"))
    j = tmp_path / "ga.json"
    assert main(["optimize", "--loads", str(f), "--aggregate", "mean", "--population", "4", "--generations", "1",
                 "--quiet", "--json", str(j), *short]) == 0
    best = json.loads(j.read_text())["best"]
    assert [c["name"] for c in best["cases"]] == ["nominal", "fast"] and best["metrics"]["aggregate"] == "mean"
    fits = [c["metrics"]["f3"] for c in best["cases"]]
    assert best["fitness"] == pytest.approx((fits[0] + 0.5 * fits[1]) / 1.5, rel=1e-12)


@pytest.mark.parametrize("toml, text", [
    ('[[case]]\nname = "a"\nunbalance_mas_kg = 0.3\n', "unknown field 'unbalance_mas_kg'"),
    ('[[case]]\nname = "a"\n\n[[case]]\nname = "a"\nrpm = 1200\n', "case name 'a' is given twice"),
    ('[[case]]\nname = "a"\nunbalance_mass_kg = -0.3\n', "unbalance_mass_kg must be > 0, got -0.3"),
    ('[[case]]\nname = "a"\nweight = -1\n', "weight must be >= 0, got -1"),
    ('description = "nothing"\n', "has no case"),
    ('[[case]]\nname = "a"\nrpm = "fast"\n', "rpm must be a finite number"),
    ('[[case]]\nname = "a"\nmotor_torque_limit_Nm = 0\n', "motor_torque_limit_Nm must be > 0"),
    ('[[case]]\nname = "a"\nunbalance_offset_m = 0.1\n', "does not act on washer2d"),
    ('[[case\n', "does not parse as TOML"),
])
def test_bad_load_sets_are_one_line_exit_2(tmp_path, capsys, toml, text):
    from twin.cli import main

    f = tmp_path / "bad.toml"
    f.write_text(toml)
    assert main(["simulate", "--loads", str(f)]) == 2
    err = capsys.readouterr().err
    assert text in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv, text", [
    (["--profile-genes", "tau_s=-1:3"], "profile gene tau_s: bounds -1:3 s must lie in [0.05, 10] s"),
    (["--profile-genes", "plateau_s=0:20"], "must lie in [0, 12) s, before the end of the run"),
    (["--profile-genes", "spin"], "unknown profile gene 'spin'"),
    (["--profile-genes", "plateau_rpm=100:1000,plateau_s"], "above the lowest top speed"),
    (["--profile-genes", "rpm", "--loads", "loads"], "both set the profile's rpm"),
    (["--space", "fixed"], "--space fixed leaves nothing to search"),
    (["--loads", "loads", "--objectives", "transient,steady"], "NSGA-II objectives over a load set"),
    (["--aggregate", "mean"], "--aggregate applies to --loads only"),
    (["--plateau-s", "3"], "needs a plateau speed"),
    (["--profile-genes", "tau_s"], "need the transient window to cover the whole spin-up"),
])
def test_bad_profile_genes_and_robust_options_are_one_line_exit_2(capsys, argv, text):
    from twin.cli import main

    assert main(["optimize", "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert text in err and len(err.strip().splitlines()) == 1


def test_a_load_set_run_resumes_from_its_checkpoint_and_refuses_other_loads(twin2d, tmp_path, capsys):
    from twin.core import space as space_mod
    from twin.cli import main
    from twin.core.machine import Machine as M
    from twin.studies.optimize import GASettings, Interrupted, optimize

    f = tmp_path / "two.toml"
    f.write_text('[[case]]\nname = "nominal"\n\n[[case]]\nname = "fast"\nrpm = 1200\n')
    ls = loads_mod.load(f)
    machine = M.load(twin2d.where.replace("washer2d.xml", "rig.json"), base=twin2d.machine)
    settings = GASettings(population=4, generations=3, seed=1, mode="paper", stall_tolerance=0.0)
    ev = Evaluator(twin2d, machine, SHORT, WINDOWS, SimOptions(), loads=ls)
    full = optimize(twin2d, space_mod.paper(), settings, machine, SHORT, WINDOWS, evaluator=ev)
    ckpt = tmp_path / "ga.ckpt"

    def stop_at_1(g):
        if g.generation == 1:
            raise KeyboardInterrupt

    with pytest.raises(Interrupted):
        optimize(twin2d, space_mod.paper(), settings, machine, SHORT, WINDOWS, evaluator=ev, checkpoint=ckpt,
                 progress=stop_at_1)
    assert main(["optimize", "--resume", str(ckpt), "--quiet"]) == 2
    assert "made with --loads" in capsys.readouterr().err
    assert main(["optimize", "--resume", str(ckpt), "--loads", "loads", "--quiet"]) == 2
    assert "differ from the checkpoint's" in capsys.readouterr().err
    other = tmp_path / "other.toml"  # the same names and weights, another case: refused, naming it
    other.write_text('[[case]]\nname = "nominal"\n\n[[case]]\nname = "fast"\nrpm = 1100\n')
    assert main(["optimize", "--resume", str(ckpt), "--loads", str(other), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "changes load case 'fast'" in err and "\n" not in err
    j = tmp_path / "done.json"
    assert main(["optimize", "--resume", str(ckpt), "--loads", str(f), "--quiet", "--json", str(j)]) == 0
    done = json.loads(j.read_text())
    assert done["history"] == json.loads(json.dumps([g.as_dict() for g in full.history]))
    assert done["best"]["fitness"] == full.best_fitness and len(done["best"]["cases"]) == 2


def test_profile_genes_alone_search_the_drive_of_a_fixed_suspension(tmp_path):
    from twin.cli import main

    j = tmp_path / "p.json"
    assert main(["optimize", "--space", "fixed", "--design", "paper", "--profile-genes", "tau_s=0.4:0.8",
                 "--population", "4", "--generations", "1", "--quiet", "--json", str(j), "--machine", "model",
                 "--tau", "0.6", "--duration", "6", "--transient", "0:4", "--steady", "4:6",
                 "--set", "motor_torque_limit_Nm=100"]) == 0
    r = json.loads(j.read_text())
    assert set(r["best"]["design"]) == {*PRESETS["paper"], "profile.tau_s"}
    assert {k: r["best"]["design"][k] for k in PRESETS["paper"]} == PRESETS["paper"].as_dict()
    assert 0.4 <= r["best_profile"]["tau_s"] <= 0.8 == r["space"]["genes"]["profile.tau_s"]["high"]
    assert r["best"]["metrics"]["spin_up_s"] > 0 and r["machine"]["motor_torque_limit_Nm"] == 100
