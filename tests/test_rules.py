"""One rule each, everywhere: a value that cannot act or cannot be is refused by name, a value
outside a declared range only on purpose, a value a load set writes over is refused, pairs are
checked as pairs before any work, and the API runs the command line's default machine."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from twin import Design, Machine, SpinProfile, evaluate, load_model, simulate
from twin.cli import main
from twin.core.errors import InputError
from twin.core.metrics import Windows
from twin.core.runs import Runs
from twin.evaluation.backend import LocalBackend
from twin.evaluation.loads import Case, LoadSet, LoadSets
from twin.model import admissible
from twin.model.twin_model import TwinModel, default_machine, models_dir
from twin.recording.live import check_target
from twin.sim.options import SimOptions
from twin.sim import engine
from twin.sim.runnable import FILTER_STABLE, check_runs
from twin.studies import sweep as sw
from twin.studies.envelope import envelope, format_table
from twin.studies.sensitivity import sensitivity

SHORT = SpinProfile(rpm=600, tau_s=0.4, duration_s=1.5)  # 300 steps: runs of a few ms
STEADY = SpinProfile(rpm=600, tau_s=0.2, duration_s=1.5)  # at its top speed over the steady window
WINDOWS = Windows(transient=(0.0, 1.0), steady=(1.0, 1.5))
SRC = Path(__file__).resolve().parent.parent / "src" / "twin"


@pytest.fixture(scope="module")
def planar():
    return load_model("washer2d")


@pytest.fixture(scope="module")
def semi():
    return load_model("washer2d_semiactive")


@pytest.fixture(scope="module")
def feedback():
    return load_model("washer2d_feedback")


def _runs(twin, **values):
    return Runs.of([twin.design.replace(**values)], twin.machine, SHORT)


def with_numeric(name: str, numeric: str, value: float) -> TwinModel:
    """A shipped model with one <numeric> changed (law parameters that are not design variables)."""
    xml = (models_dir() / f"{name}.xml").read_text()
    xml, n = re.subn(rf'(<numeric name="{re.escape(numeric)}" data=")[^"]*(")', rf"\g<1>{value!r}\2", xml)
    assert n == 1
    return TwinModel(xml, where=f"{name} ({numeric} {value})")


# -- a machine value that cannot act, or cannot be ----------------------------------------------------------
def test_an_axial_offset_on_a_planar_model_is_refused_from_set_a_machine_file_a_csv_and_the_api(planar, tmp_path,
                                                                                                  capsys):
    machine = default_machine(planar).replace(unbalance_offset_m=0.1)
    with pytest.raises(InputError, match="unbalance_offset_m = 0.1 m does not act on washer2d"):
        simulate(planar, planar.design, machine, SHORT)
    assert main(["simulate", "--set", "ey=0.1"]) == 2
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"unbalance_offset_m": 0.1}))
    assert main(["simulate", "--machine", str(f)]) == 2
    csv = tmp_path / "d.csv"
    csv.write_text("k,c,xs,zs,xd,zd,ey\n6155,308.6,0.075,0.19,0.075,0.205,0.0\n6155,308.6,0.075,0.19,0.075,0.205,0.1\n")
    assert main(["sweep", "--designs", str(csv), "--top", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("does not act on washer2d") == 3 and "row 1: unbalance_offset_m = 0.1 m" in err
    assert "1 designs:" not in err  # refused before any row ran


def test_the_offset_acts_where_feet_read_its_moment_and_a_load_case_may_set_it_there():
    floor = load_model("washer2d_floor")  # a planar tub in a cabinet on feet: the offset rocks the cabinet
    assert admissible.offset_acts(floor) and not admissible.offset_acts(load_model("washer2d"))
    loads = LoadSet((Case("front", (("unbalance_offset_m", -0.15),)),))
    loads.check(floor, default_machine(floor), SpinProfile(rpm=900, tau_s=0.6, duration_s=6.0),
                Windows(steady=(4.0, 6.0)))  # refused as "does not act" before: it does


def test_an_unbalance_outside_the_drum_is_refused():
    w3 = load_model("washer3d")
    drum = admissible.drum_extent(w3)
    assert (drum.y_min, drum.y_max) == pytest.approx((-0.18, 0.18), abs=1e-12)  # the cylinder's half-length
    admissible.check_machine(w3, w3.machine.replace(unbalance_offset_m=0.18))  # at the end wall: fine
    with pytest.raises(InputError, match=r"unbalance_offset_m = 5 m puts the unbalance outside the drum"):
        simulate(w3, w3.design, w3.machine.replace(unbalance_offset_m=5.0), SHORT)
    with pytest.raises(InputError, match="unbalance_radius_m = 2 m puts the unbalance outside the drum"):
        simulate(w3, w3.design, w3.machine.replace(unbalance_radius_m=2.0), SHORT)


# -- declared ranges, and values a law cannot carry out --------------------------------------------------------
def test_a_design_value_outside_its_declared_range_runs_only_on_purpose(semi, capsys):
    d = semi.design.replace(c_hi=2500.0)  # twin:levels:c_hi 400 .. 2000
    with pytest.raises(InputError, match=r"c_hi = 2500 N s/m lies outside the range the model declares for it, "
                                         r"400 .. 2000 N s/m \(twin:levels:c_hi\); .*`beyond_declared=True`"):
        evaluate(semi, [d], None, SHORT, WINDOWS)
    check_runs(semi, _runs(semi, c_hi=2500.0), SimOptions(beyond_declared=True))  # on purpose
    assert main(["simulate", "--model", "washer2d_semiactive", "--set", "c_hi=2500"]) == 2
    assert "--beyond-declared" in capsys.readouterr().err
    tilted = load_model("washer3d_floor")
    with pytest.raises(InputError, match="tilt = 3.2 rad lies outside"):  # twin:bounds:tilt 0 .. 0.2618
        check_runs(tilted, _runs(tilted, tilt=3.2), SimOptions())


@pytest.mark.parametrize("numeric, value, text", [
    ("twin:control:sample_hz", 0.1, "sample_hz = 0.1 Hz cannot follow the tub"),
    ("twin:control:sample_hz", 1000.0, "sample_hz = 1000 Hz is faster than the step"),
    ("twin:control:delay_s", 100.0, "delay_s = 100 s is not shorter than the run"),
])
def test_a_feedback_law_that_could_never_act_is_refused_before_it_runs(numeric, value, text):
    twin = with_numeric("washer2d_feedback", numeric, value)
    with pytest.raises(InputError, match=text):
        simulate(twin, twin.design, twin.machine, SpinProfile())


def test_a_response_time_the_step_cannot_resolve_is_refused_with_the_step_that_fixes_it():
    twin = with_numeric("washer2d_semiactive", "twin:control:tau_s", 0.001)
    with pytest.raises(InputError, match=r"tau_s = 0.001 s is shorter than the step resolves: rk4 at dt = 0.005 s .*"
                                         r"`timestep_s=0.001`"):
        simulate(twin, load_model("washer2d_semiactive").design, None, SHORT)
    check_runs(twin, _runs(twin), SimOptions(timestep_s=0.001))  # the step it names


def test_the_response_time_limit_is_where_rk4_diverges():
    """RK4 integrates the damper's filter stably below dt / tau_s = 2.785 (FILTER_STABLE): the runner,
    which the front door's check guards, diverges just above it and runs clean just below."""
    semi = load_model("washer2d_semiactive")
    design = semi.design.replace(on=0.0)  # on from the start: the filter works over the whole run
    status = {}
    for ratio in (0.97, 1.03):
        twin = with_numeric("washer2d_semiactive", "twin:control:tau_s", 0.005 / (ratio * FILTER_STABLE["rk4"]))
        status[ratio] = engine.simulate(twin, [design], [twin.machine], [SHORT], SimOptions(check_step="never"))[0].status
    assert status == {0.97: "ok", 1.03: "diverged"}


def test_a_live_viewer_address_needs_a_real_port():
    assert check_target("rerun+http://127.0.0.1:9876/proxy")
    for bad in ("rerun+http://127.0.0.1:99999/proxy", "rerun+http://127.0.0.1:0/proxy", "rerun+http://:9876/proxy"):
        with pytest.raises(InputError, match="port from 1 to 65535"):
            check_target(bad)


# -- a value a load set writes over ----------------------------------------------------------------------------
def test_a_swept_or_set_machine_value_the_load_set_writes_over_is_refused(planar, tmp_path, capsys):
    grid = tmp_path / "um.toml"
    grid.write_text("[unbalance_mass_kg]\nlevels = [0.5, 2.0]\n")
    plan = sw.grid_plan(*sw.load_sweep_space(grid, planar.design), default_machine(planar))
    loads = LoadSet((Case("a", (("unbalance_mass_kg", 0.3),)), Case("b")))
    with pytest.raises(InputError, match="the sweep's unbalance_mass_kg column sets unbalance_mass_kg, but the load set "
                                         r"\(case a\) writes its own"):
        sw.run_sweep(planar, plan, loads=loads, profile=STEADY, windows=WINDOWS)
    with pytest.raises(InputError, match="writes its own unbalance_mass_kg"):
        sw.run_sweep(planar, plan, backend=LoadSets(LocalBackend(), loads), profile=STEADY, windows=WINDOWS)
    for argv in (["--set", "unbalance_mass_kg=2.0"], ["--set", "mu=2.0"], ["--rpm", "1400"]):
        assert main(["simulate", "--loads", "loads", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("writes its own") == 3 and "--rpm sets rpm" in err


# -- envelope and sensitivity through any evaluator ------------------------------------------------------------
def test_an_envelope_over_a_load_set_is_the_worst_of_its_plain_envelopes(planar):
    machine = default_machine(planar)
    angles = (0.0, math.pi)
    loads = LoadSet(tuple(Case(f"b{i}", (("unbalance_angle_rad", a),)) for i, a in enumerate(angles)))
    kw = dict(profile=STEADY, masses_kg=(0.7,), rpms=(500.0, 600.0), windows=WINDOWS)
    env = envelope(planar, planar.design, machine, backend=LoadSets(LocalBackend(), loads), **kw)
    plain = [envelope(planar, planar.design, machine.replace(unbalance_angle_rad=a), **kw) for a in angles]
    assert np.array_equal(env.margin_N, np.minimum(*(p.margin_N for p in plain)))
    assert np.array_equal(env.excursion_mm, np.maximum(*(p.excursion_mm for p in plain)))
    assert np.array_equal(env.safe, plain[0].safe & plain[1].safe)
    assert env.max_safe_rpm and format_table(env) and env.as_dict()["grid"]
    with pytest.raises(InputError, match="the envelope's grid of unbalance masses sets unbalance_mass_kg"):
        envelope(planar, planar.design, machine, backend=LoadSets(LocalBackend(), LoadSet(
            (Case("heavy", (("unbalance_mass_kg", 1.0),)),))), **kw)


def test_a_sensitivity_over_a_load_set_is_the_plain_study_of_its_case(planar):
    case = LoadSet((Case("heavy", (("unbalance_mass_kg", 1.0),)),))
    kw = dict(profile=SHORT, windows=WINDOWS, steps=(10.0,), variables=("k",))
    got = sensitivity(planar, planar.design, backend=LoadSets(LocalBackend(), case), **kw)
    want = sensitivity(planar, planar.design, default_machine(planar).replace(unbalance_mass_kg=1.0), **kw)
    assert got.columns() == want.columns() and got.elasticities == want.elasticities


# -- controlled-damper pairs, as pairs, before any work -----------------------------------------------------
def test_a_sweep_row_is_checked_as_a_pair_not_against_the_models_own_design(semi, feedback):
    free = SimOptions(beyond_declared=True)

    def plan(twin, rows):
        designs = np.array([twin.design.replace(**r).as_tuple() for r in rows])
        return sw.Plan(np.arange(len(rows)), designs, base_machine=twin.machine, design_names=twin.variable_names)

    sw.check_plan(semi, plan(semi, [{"on": 5.0, "off": 30.0}]), SHORT, free)  # refused "on 40, off 30" before
    sw.check_plan(feedback, plan(feedback, [{"on": 12.0, "off": 8.0}]), SHORT, free)  # refused quoting on = 7
    with pytest.raises(InputError, match=r"row 1 \(on = 5, off = 8\): twin:control:off_mm \(8\) must not exceed"):
        sw.check_plan(feedback, plan(feedback, [{"on": 12.0, "off": 8.0}, {"on": 5.0, "off": 8.0}]), SHORT, free)
    with pytest.raises(InputError, match="row 0: off = 30 rpm lies outside the range"):
        sw.check_plan(semi, plan(semi, [{"on": 5.0, "off": 30.0}]), SHORT)


def test_a_design_space_is_checked_as_ranges_of_the_pair(semi):
    from twin.core.space import DesignSpace, Gene

    apart = DesignSpace((Gene("on", 0.0, 10.0), Gene("off", 20.0, 30.0)), semi.design)
    semi.check_space(apart, semi.machine, free=True)  # no pair can invert: refused before
    with pytest.raises(InputError, match="outside the model's declared ranges: off = 20 rpm"):
        semi.check_space(apart, semi.machine)
    crossing = DesignSpace((Gene("on", 0.0, 120.0), Gene("off", 100.0, 600.0)), semi.design)
    with pytest.raises(InputError, match="on_rpm may reach 120 while twin:control:off_rpm may go down to 100"):
        semi.check_space(crossing, semi.machine, free=True)


def test_a_sensitivity_study_that_would_invert_the_pair_is_refused_before_any_simulation(feedback):
    done = []
    for options, text in ((None, r"-50 % step of on .*on = 3.5 mm lies outside the range"),
                          (SimOptions(beyond_declared=True), r"-50 % step of on .*off_mm \(5\) must not exceed")):
        with pytest.raises(InputError, match=text):
            sensitivity(feedback, feedback.design, options=options, progress=done.append)
    assert done == []


# -- one default machine, one home of each rule ------------------------------------------------------------------
def test_the_api_runs_the_command_lines_default_machine(planar):
    rig = Machine.load(models_dir() / "rig.json", base=planar.machine)
    assert default_machine(planar) == rig != planar.machine
    traj = simulate(planar, planar.design, profile=SHORT)[0]
    assert traj.machine == rig
    assert evaluate(planar, [planar.design], None, SHORT, WINDOWS)[0].as_dict() == \
        evaluate(planar, [planar.design], rig, SHORT, WINDOWS)[0].as_dict()
    with pytest.raises(InputError, match="the plan has no base machine yet"):
        sw.Plan(np.arange(1), np.array([planar.design.as_tuple()])).machine_list([0])


def test_the_default_windows_and_the_table2_labels_are_written_once():
    def homes(rule):
        return [str(f.relative_to(SRC)) for f in SRC.rglob("*.py") if re.search(rule, f.read_text(), re.I)]

    assert homes(r"transient.*\(0\.0, 5\.0\)") == homes(r"\"x transient max") == ["core/metrics.py"]
    assert homes(r"\b10(\.0)?[,:] ?12\b") == []  # the steady window: the run's last STEADY_S, placed by Windows
