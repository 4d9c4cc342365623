"""Any suspension the engine can express, described only in XML: declared per-element variables,
asymmetric layouts, friction dampers (against the independent reference), and every command on them.

Tolerances: an asymmetric frictionless layout within 1 % of the solve_ivp reference (RK4 at 5 ms
measures 0.02 %); friction dampers within 3 % (the issue's bar; scripts/friction_convergence.py
measures implicitfast at 0.25 ms with solreffriction 2 ms within 1.8 % of ideal Coulomb friction).
"""

import dataclasses
import json
import math

import pytest
from planar_models import Layout, Link, sidemotor_group
from reference_ode import reference_metrics

from twin import Machine, SpinProfile, TwinModel, evaluate, load_model
from twin.cli import main
from twin.core.errors import InputError, ModelError
from twin.core.metrics import Windows
from twin.studies.optimize import GASettings, optimize

KEYS = ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm", "f3")
SHORT = SpinProfile(duration_s=6.0, tau_s=0.9)
SHORT_WINDOWS = Windows((0.0, 3.0), (4.5, 6.0))
CLI_SHORT = ["--duration", "6", "--tau", "0.9", "--transient", "0:3", "--steady", "4.5:6"]


def three_springs(**kw) -> Layout:
    """An XML-only washer with three hanger springs, two dampers and its own variables."""
    custom = ('<text name="twin:variables" data="k_a k_bc x_c c"/>'
              '<text name="twin:var:k_a" data="s_a.stiffness"/>'
              '<text name="twin:var:k_bc" data="s_b.stiffness s_c.stiffness*1.5"/>'
              '<text name="twin:var:x_c" data="s_c.anchor_x*-1"/>'
              '<text name="twin:var:c" data="d_r.damping d_l.damping"/>'
              '<numeric name="twin:levels:k_a" data="4000 6000"/>'
              '<numeric name="twin:levels:k_bc" data="3000 4000"/>'
              '<numeric name="twin:bounds:x_c" data="0.05 0.12"/>'
              '<numeric name="twin:levels:c" data="200 300"/>')
    links = (Link("s_a", (0.12, 0.25), (0.07, 0.2), k=6000), Link("s_b", (0.0, 0.27), (0.02, 0.2), k=4000),
             Link("s_c", (-0.12, 0.25), (-0.09, 0.15), k=6000),
             Link("d_r", (0.12, -0.26), (0.05, -0.21), c=300), Link("d_l", (-0.1, -0.25), (-0.1, -0.18), c=300))
    return Layout(tub_m=34.288, links=links, custom=custom, **kw)


@pytest.fixture(scope="module")
def three():
    return TwinModel(three_springs().xml(), "three.xml")


def test_washer2d_results_are_unchanged(twin_model):
    """The paper's six are now one declaration in washer2d.xml; the numbers stay those of before
    (commit 77f456f): bit for bit on MuJoCo 4.0.1; MuJoCo 4.1.0 reorders a few sums (the largest
    change 1.4e-15 relative), so the displacements are held to 1e-13 relative, far below any
    physics (the margin is sum(m a) now: 1e-13 N)."""
    from twin.core.design import PRESETS

    got = evaluate(twin_model, [PRESETS["paper"]], Machine())[0]
    assert (got.x_tr_max_mm, got.x_tr_min_mm, got.z_tr_max_mm, got.z_ss_amp_mm, got.f3) == pytest.approx((
        6.138547136448166, -8.519965973154301, 6.9808869479081865, 4.541362795298995, 91.48201304333539), rel=1e-13)
    assert got.stepping_margin_N == pytest.approx(76.1878271961012, abs=1e-9)


def test_declared_variables_drive_their_targets_and_the_rest_stays_as_drawn(three):
    assert three.variable_names == ("k_a", "k_bc", "x_c", "c")
    assert dict(three.design) == pytest.approx({"k_a": 6000, "k_bc": 4000, "x_c": 0.09, "c": 300})
    m = three.compile(three.design.replace(k_bc=5000, x_c=0.06))
    assert m.tendon_stiffness[m.tendon("s_b").id] == 5000 and m.tendon_stiffness[m.tendon("s_c").id] == 7500
    import mujoco

    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    v = d.site("s_c_anchor").xpos - d.site("s_c_tub").xpos
    assert v[0] == pytest.approx(-0.06) and v[2] == pytest.approx(0.15)
    w = d.site("s_a_anchor").xpos - d.site("s_a_tub").xpos  # not driven: exactly as the XML draws it
    assert w[0] == pytest.approx(0.07, abs=1e-15) and m.tendon_stiffness[m.tendon("s_a").id] == 6000


@pytest.mark.parametrize("changes", [{}, {"k_a": 4000, "x_c": 0.12}, {"k_bc": 3000, "c": 200, "x_c": 0.05}])
def test_an_asymmetric_layout_matches_the_reference_within_1_percent(three, changes):
    d = three.design.replace(**changes)
    got = evaluate(three, [d], three.machine, SHORT, SHORT_WINDOWS)[0]
    lay = three_springs()
    scale = {"s_a": ("k_a", 1.0), "s_b": ("k_bc", 1.0), "s_c": ("k_bc", 1.5)}
    links = []
    for lk in lay.links:
        lk = dataclasses.replace(lk, k=d[scale[lk.name][0]] * scale[lk.name][1]) if lk.name in scale else \
            dataclasses.replace(lk, c=d["c"])
        if lk.name == "s_c":
            lk = dataclasses.replace(lk, vector=(-d["x_c"], lk.vector[1]))
        links.append(lk)
    ref = reference_metrics(d, three.machine, SHORT, SHORT_WINDOWS, group=dataclasses.replace(lay, links=tuple(links)).group())
    assert got.status == "ok"
    for k in KEYS:
        assert getattr(got, k) == pytest.approx(getattr(ref, k), rel=0.01), k
    assert abs(got.stepping_margin_N - ref.stepping_margin_N) < 0.01 * three.machine.machine_mass_kg * 9.81 * 0.2


def test_friction_dampers_act_and_match_ideal_coulomb_within_3_percent():
    """washer2d_sidemotor: rolling tub, side motor, gravity, xml rest lengths, 45 N friction dampers."""
    twin = load_model("washer2d_sidemotor")
    d = twin.design
    got, without = evaluate(twin, [d, d.replace(fric=10.0)], twin.machine, SHORT, SHORT_WINDOWS)
    assert got.status == "ok" and got.x_tr_min_mm != without.x_tr_min_mm  # the friction acts
    ref = reference_metrics(d, twin.machine, SHORT, SHORT_WINDOWS, group=sidemotor_group(d, twin.machine),
                            v_eps=1e-4, rtol=1e-7, atol=1e-10)
    for k in KEYS:
        assert getattr(got, k) == pytest.approx(getattr(ref, k), rel=0.03), k
    mgf = twin.machine.machine_mass_kg * 9.81 * twin.machine.friction
    assert abs(got.stepping_margin_N - ref.stepping_margin_N) < 0.03 * mgf


def test_an_xml_only_model_optimises_sweeps_and_exports_exactly(three, tmp_path, capsys):
    res = optimize(three, three.space(), GASettings(population=6, generations=2, seed=3), profile=SHORT,
                   windows=SHORT_WINDOWS)
    best = res.best_design
    assert best.names == three.variable_names and best["k_a"] in (4000, 6000) and 0.05 <= best["x_c"] <= 0.12
    assert res.best_metrics.status == "ok" and res.best_fitness > 0
    model = tmp_path / "three.xml"
    model.write_text(three_springs().xml())
    out = tmp_path / "grid.csv"
    assert main(["sweep", "--model", str(model), "--set", "x_c=0.07", "--grid", "model", "--out", str(out),
                 "--no-progress", *CLI_SHORT]) == 2  # x_c has bounds, not levels: no grid
    assert "x_c only has low/high" in capsys.readouterr().err
    assert main(["sweep", "--model", str(model), "--lhs", "4", "--out", str(out), "--no-progress", *CLI_SHORT]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[:5] == ["index", "k_a", "k_bc", "x_c", "c"]
    # Export round trip: the exported model reloads with the same design and the same metrics, bit for bit.
    d = best.replace(x_c=0.0612345678901)
    again = TwinModel(three.export_xml(d), "again.xml")
    assert again.design == d
    a = evaluate(three, [d], three.machine, SHORT, SHORT_WINDOWS)[0]
    b = evaluate(again, [again.design], again.machine, SHORT, SHORT_WINDOWS)[0]
    assert a == b


def test_every_problem_with_the_declarations_is_reported_at_once():
    lay = three_springs()
    bad = lay.xml().replace('<text name="twin:var:k_a" data="s_a.stiffness"/>',
                            '<text name="twin:var:k_a" data="s_z.stiffness s_a.springiness"/>')
    bad = bad.replace('<text name="twin:var:c" data="d_r.damping d_l.damping"/>',
                      '<text name="twin:var:c" data="d_r.damping d_r.damping"/>')
    bad = bad.replace('data="3000 4000"', 'data="-3000 4000"').replace('data="200 300"', 'data="200 900"')
    bad = bad.replace('<numeric name="twin:levels:c"', '<numeric name="twin:bounds:c" data="150 400"/><numeric name="twin:levels:c"')
    with pytest.raises(ModelError) as e:
        TwinModel(bad, "bad.xml")
    msg = str(e.value)
    for part in ("no tendon or joint 's_z'", "unknown attribute 'springiness'", "target d_r.damping is driven twice",
                 "declared level -3000 makes s_b.stiffness negative", "levels 200 .. 900 lie outside its bounds 150 .. 400"):
        assert part in msg, part
    assert "\n" not in msg
    disagree = lay.xml().replace('<spatial name="d_l" stiffness="0.0" damping="300"', '<spatial name="d_l" stiffness="0.0" damping="250"')
    with pytest.raises(ModelError, match="variable 'c': its targets disagree in the XML .*d_l.damping gives 250"):
        TwinModel(disagree, "disagree.xml")


def test_cli_works_with_the_models_own_variables(tmp_path, capsys):
    j, x = tmp_path / "r.json", tmp_path / "m.xml"
    assert main(["simulate", "--model", "washer2d_sidemotor", "--set", "x_l=0.07", "--set", "fric=30", *CLI_SHORT,
                 "--json", str(j), "--export", str(x)]) == 0
    r = json.loads(j.read_text())
    assert list(r["design"]) == ["k_r", "k_l", "fric", "x_l", "zd", "cw"] and r["design"]["x_l"] == 0.07
    assert r["integrator"]["name"] == "implicitfast" and r["integrator"]["timestep_s"] == 0.00025
    j2 = tmp_path / "r2.json"
    assert main(["simulate", "--model", str(x), *CLI_SHORT, "--json", str(j2)]) == 0
    assert json.loads(j2.read_text())["metrics"] == r["metrics"]  # the export runs what ran
    capsys.readouterr()  # (a run that worked ends with a hint on stderr)
    for argv, text in ((["--set", "k=5000"], "unknown --set name 'k'"),
                       (["--design", "paper"], "--design paper sets k c xs zs xd zd; this model's variables are"),
                       (["--set", "fric=-5"], "design fric = -5 makes shock_r.frictionloss negative")):
        assert main(["simulate", "--model", "washer2d_sidemotor", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and text in err[0], err
    assert main(["inspect", "washer2d_sidemotor"]) == 0
    out = capsys.readouterr().out
    assert "fric = 45 N: shock_r.frictionloss shock_l.frictionloss" in out
    assert "x_l  = 0.09 m: hanger_l.anchor_x*-1" in out


def test_a_legacy_model_keeps_the_paper_six_it_can_imply(tmp_path, capsys):
    """A model without twin:var: keeps the implied paper six; those its asymmetric layout cannot
    imply are left out (with a note), and the model still runs as drawn."""
    from test_contract import XML as LEGACY

    asym = LEGACY.replace('<site name="spring2_cabinet" pos="-0.175 0 0.95"/>',
                          '<site name="spring2_cabinet" pos="-0.19 0 0.87"/>')
    twin = TwinModel(asym, "asym.xml")
    assert twin.variable_names == ("k", "c", "xd", "zd")
    assert any(n.startswith("xs not implied") for n in twin.contract.notes)
    assert evaluate(twin, [twin.design], twin.machine, SHORT, SHORT_WINDOWS)[0].status == "ok"
    with pytest.raises(InputError, match="unknown design variable 'xs'"):
        twin.design.replace(xs=0.1)
    assert math.isfinite(twin.design["k"])
