"""Semi-active dampers: the MJCF contract, the scheduled damper against the independent reference,
and its force in the tensions, the cabinet force and the stepping check.

Tolerance 1 % on every Table-2 measure, f3 and the stepping margin (the margin in N against
M g fc, as tests/test_physics.py compares it). `python scripts/semiactive_study.py --convergence`
measures the default RK4 at 5 ms within 0.37 % of the reference on these cases (the worst: the
original design at the envelope's corners, 2000 N s/m and tau_s 5 ms; 0.12 % at 2.5 ms) and the
margin within 0.16 % of M g fc, so 1 % leaves a margin and still catches a wrong sign, gain or
switching time.
"""

import numpy as np
import pytest
from reference_ode import Schedule, paper_group, reference_metrics

from twin import SimOptions, SpinProfile, evaluate, load_model, simulate
from twin.core.design import Design
from twin.core.errors import InputError, ModelError
from twin.model.twin_model import TwinModel, models_dir
from twin.core.metrics import compute_metrics, stepping_margin
from twin.sim.engine import differences

KEYS = ("x_tr_max_mm", "x_tr_min_mm", "z_tr_max_mm", "z_tr_min_mm", "x_ss_amp_mm", "z_ss_amp_mm", "f3")
SIX = ("k", "c", "xs", "zs", "xd", "zd")
REF_RTOL = 1e-8  # the reference's tolerance: within 1e-7 of rtol 1e-10 on these measures, in half the time
F3_DESIGN = dict(k=5000, c=364.29, xs=0.0729, zs=0.1717, xd=0.0871, zd=0.1459)  # the paper's f3 optimum


@pytest.fixture(scope="module")
def semi():
    return load_model("washer2d_semiactive")


def _xml(replace: dict[str, str] | None = None) -> str:
    xml = (models_dir() / "washer2d_semiactive.xml").read_text()
    for a, b in (replace or {}).items():
        assert a in xml, a
        xml = xml.replace(a, b)
    return xml


# -- the contract ---------------------------------------------------------------------------------------
def test_shipped_model_declares_its_law_and_variables(semi):
    c = semi.contract.control
    assert c.law == "schedule" and c.dampers == ("damper1", "damper2")
    assert c.values == {"c_high": 1200.0, "tau_s": 0.015, "on_rpm": 40.0, "off_rpm": 250.0}
    assert semi.variable_names == SIX + ("c_hi", "on", "off")
    assert {v.name: v.unit for v in semi.variables}["c_hi"] == "N s/m"
    space = semi.space()
    assert [g.name for g in space.genes][-3:] == ["c_hi", "on", "off"]


def test_the_damper_actuator_carries_c_high_minus_c_low_and_tau(semi):
    d = semi.design.replace(c=200.0, c_hi=2000.0)
    m = semi.compile(d)
    for name in ("damper1", "damper2"):
        a = m.actuator(f"twin_semiactive_{name}")
        assert a.gainprm[2] == -(2000.0 - 200.0) and a.dynprm[0] == 0.015
        assert m.tendon_damping[m.tendon(name).id] == 200.0


@pytest.mark.parametrize("edit, message", [
    ({'data="schedule"': 'data="bangbang"'}, "twin:control must name the law"),
    ({'<numeric name="twin:control:off_rpm" data="250"/>': ""}, "needs <numeric name=\"twin:control:off_rpm\"/>"),
    ({'<numeric name="twin:control:off_rpm" data="250"/>':
      '<numeric name="twin:control:off_rpm" data="250"/><numeric name="twin:control:on_mm" data="3"/>'},
     "twin:control:on_mm is not a parameter of law 'schedule'"),
    ({'name="twin:semiactive" data="damper1 damper2"': 'name="twin:semiactive" data="damper1 spring1"'}, "'spring1' is not one of the model's dampers"),
    ({'name="twin:control:tau_s" data="0.015"': 'name="twin:control:tau_s" data="0"'}, "twin:control:tau_s must be > 0"),
    ({'name="twin:control:c_high" data="1200"': 'name="twin:control:c_high" data="-5"'}, "twin:control:c_high must be >= 0"),
    ({'name="twin:control:on_rpm" data="40"': 'name="twin:control:on_rpm" data="400"'},
     "twin:control:on_rpm (400) must not exceed twin:control:off_rpm (250)"),
    ({'data="control.c_high"': 'data="control.sample_hz"'}, "declares no <numeric name=\"twin:control:sample_hz\"/>"),
    ({'data="control.c_high"': 'data="damper1.c_high"'}, "a law parameter is written control.NAME"),
    ({'<numeric name="twin:levels:on" data="0 10 20 30 40 50 60 80"/>':
      '<numeric name="twin:levels:on" data="0 10 20 30 40 50 60 120"/>'},
     "twin:control:on_rpm may reach 120 while twin:control:off_rpm may go down to 100"),
    ({'<text name="twin:semiactive" data="damper1 damper2"/>': ""}, "need <text name=\"twin:semiactive\""),
])
def test_bad_declarations_are_refused_by_name(edit, message):
    with pytest.raises(ModelError) as e:
        TwinModel(_xml(edit))
    assert message in str(e.value)


def test_a_design_that_inverts_the_band_is_refused(semi):
    with pytest.raises(InputError, match="on_rpm .* must not exceed"):
        semi.compile(semi.design.replace(on=300.0))


def test_export_round_trip_is_exact(semi, tmp_path):
    d = semi.design.replace(c=221.43, c_hi=1500.0, on=30.0, off=400.0, xd=0.0871)
    back = TwinModel(semi.export_xml(d))
    assert back.design == d and back.contract.control == semi.contract.control.__class__(
        "schedule", ("damper1", "damper2"), (("c_high", 1500.0), ("tau_s", 0.015), ("on_rpm", 30.0), ("off_rpm", 400.0)))
    # every array but the drawn cylinders' orientation (visual geoms, written with 6 digits as for washer2d)
    assert differences(back.compile(), semi.compile(d)) in ([], ["geom_quat"])
    a, b = evaluate(semi, [d])[0], evaluate(back, [back.design])[0]
    assert a.as_dict() == b.as_dict()


# -- physics ----------------------------------------------------------------------------------------------
def test_a_schedule_that_never_switches_on_is_the_passive_machine(semi, twin_model):
    six = twin_model.design
    never = semi.design.replace(**{k: six[k] for k in SIX}, on=80.0, off=100.0)
    profile = SpinProfile(rpm=60.0)  # the band lies above the top speed: u = s = 0 throughout
    a = simulate(semi, never, profile=profile)[0]
    b = simulate(twin_model, six, profile=profile)[0]
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.force, b.force)
    assert not a.control["damper1"]["s"].any() and not a.control["damper1"]["u"].any()


CASES = [  # (the six, c_high, schedule, profile)
    (F3_DESIGN, 1200.0, Schedule(40, 250, 0.015), SpinProfile()),
    (dict(k=6155, c=308.6, xs=0.075, zs=0.19, xd=0.075, zd=0.205), 2000.0, Schedule(30, 400, 0.005),
     SpinProfile()),  # the paper's original design at the envelope's corners
    (dict(k=7500, c=150, xs=0.1301, zs=0.09, xd=0.03, zd=0.207), 1500.0, Schedule(20, 300, 0.015),
     SpinProfile(kind="updown", rpm=900, duration_s=12.0, down_at_s=9.0)),  # switched again on the way down
]


@pytest.mark.parametrize("six, c_high, schedule, profile", CASES, ids=["f3", "original-corners", "flat-updown"])
def test_scheduled_damper_matches_the_reference(semi, six, c_high, schedule, profile):
    xml = _xml({'name="twin:control:tau_s" data="0.015"': f'name="twin:control:tau_s" data="{schedule.tau_s!r}"'})
    twin = TwinModel(xml) if schedule.tau_s != 0.015 else semi
    d = twin.design.replace(**six, c_hi=c_high, on=float(schedule.on_rpm), off=float(schedule.off_rpm))
    windows = None
    if profile.kind == "updown":
        from twin.core.metrics import Windows
        windows = Windows(transient=(0.0, 5.0), steady=(6.0, 8.0))
    got = evaluate(twin, [d], twin.machine, profile=profile, windows=windows)[0]  # the reference's machine
    assert got.status == "ok"
    paper = Design(**six)
    ref = reference_metrics(paper, twin.machine, profile, windows, group=paper_group(paper, twin.machine, schedule, c_high),
                            rtol=REF_RTOL, atol=REF_RTOL * 1e-3)
    for k in KEYS:
        assert getattr(got, k) == pytest.approx(getattr(ref, k), rel=0.01), k
    mgfc = twin.machine.machine_mass_kg * 9.81 * twin.machine.friction
    assert abs(got.stepping_margin_N - ref.stepping_margin_N) < 0.01 * mgfc
    assert got.stepping_ok == ref.stepping_ok


def test_the_schedule_changes_the_run(semi):
    """Against its own passive run (c_high = c, below the declared levels: on purpose): the on state must
    act (a test that cannot fail otherwise)."""
    d = semi.design.replace(**F3_DESIGN, c_hi=2000.0, on=30.0, off=400.0)
    on, off = evaluate(semi, [d, d.replace(c_hi=F3_DESIGN["c"])], options=SimOptions(beyond_declared=True))
    assert abs(on.x_tr_max_mm - off.x_tr_max_mm) > 1.0


def test_the_controlled_force_is_in_the_tensions_and_the_cabinet_force(semi):
    d = semi.design.replace(**F3_DESIGN, c_hi=2000.0, on=30.0, off=400.0)
    tr = simulate(semi, d)[0]
    c = tr.control["damper1"]
    on = c["s"] > 0.5
    assert on.any() and (~on).any()
    np.testing.assert_allclose(c["c_Ns_per_m"], 364.29 + (2000.0 - 364.29) * c["s"])
    np.testing.assert_allclose(c["power_W"], c["force_N"] ** 2 / c["c_Ns_per_m"])
    # The group feels only the elements (gravity off): the cabinet force is -sum T u, u from each
    # element's tub site towards its anchor, so tensions that missed the controlled part would not add up.
    m = semi.compile(d)
    tub = m.body("tub").pos[[0, 2]] + np.stack([tr.x, tr.z], axis=1)
    pull = np.zeros((len(tr.t), 2))
    for j, e in enumerate(semi.contract.elements):
        u = m.site(e.cabinet_site).pos[[0, 2]] - (tub + m.site(e.tub_site).pos[[0, 2]])
        pull += tr.tension[:, [j]] * u / np.linalg.norm(u, axis=1, keepdims=True)
    np.testing.assert_allclose(-pull, tr.force, rtol=0, atol=1e-6 * np.abs(tr.force).max())
    assert np.abs(tr.tension[on, 2]).max() > 2 * np.abs(tr.tension[~on, 2][tr.t[~on] < 2.0]).max() / 2
    # and the stepping margin the metrics report comes from that force
    margin = stepping_margin(tr.f_hor, tr.f_ver, tr.machine.machine_mass_kg, tr.machine.friction)
    assert compute_metrics(tr).stepping_margin_N == pytest.approx(float(margin.min()))


def test_many_worlds_equal_one_model_per_design(semi):
    ds = [semi.design.replace(**F3_DESIGN, c_hi=x, on=o, off=f) for x, o, f in ((1200.0, 40.0, 250.0),
                                                                                 (2000.0, 30.0, 400.0),
                                                                                 (600.0, 0.0, 150.0))]
    a = simulate(semi, ds)
    b = simulate(semi, ds, options=SimOptions(engine="models"))
    for ta, tb in zip(a, b):
        np.testing.assert_array_equal(ta.x, tb.x)
        np.testing.assert_array_equal(ta.tension, tb.tension)
        np.testing.assert_array_equal(ta.control["damper2"]["s"], tb.control["damper2"]["s"])


# -- the amplitude feedback law ------------------------------------------------------------------------------
FEEDBACK = {'<text name="twin:control" data="schedule"/>': '<text name="twin:control" data="amplitude"/>',
            '<numeric name="twin:control:on_rpm" data="40"/>': '<numeric name="twin:control:on_mm" data="4"/>',
            '<numeric name="twin:control:off_rpm" data="250"/>':
                '<numeric name="twin:control:off_mm" data="3"/><numeric name="twin:control:sample_hz" data="100"/>'
                '<numeric name="twin:control:delay_s" data="0.01"/>',
            'control.on_rpm': 'control.on_mm', 'control.off_rpm': 'control.off_mm',
            'name="twin:levels:on" data="0 10 20 30 40 50 60 80"': 'name="twin:levels:on" data="3 4 5 6"',
            'name="twin:levels:off" data="100 150 200 250 300 400 500 600"': 'name="twin:levels:off" data="1 2 3"',
            '0.205 1200 40 250"': '0.205 1200 4 3"'}


@pytest.fixture(scope="module")
def amplitude():
    return TwinModel(_xml(FEEDBACK), "amplitude.xml")


def test_feedback_law_decides_only_from_what_it_senses(amplitude):
    """Replaying the run's own accelerometer and drum speed through the law gives its commands."""
    from twin.sim.control import Amplitude, params_of

    d = amplitude.design.replace(**F3_DESIGN)
    tr = simulate(amplitude, d)[0]
    assert tr.ok
    u = tr.control["damper1"]["u"]
    assert u.min() == 0.0 and u.max() == 1.0  # it switches, both ways
    law = Amplitude([params_of(amplitude.compile(d), amplitude.contract.control)], tr.dt)
    every, delay = law.timing.every, law.timing.delay
    assert (every, delay) == (2, 2)  # 100 Hz and 10 ms at 5 ms steps
    want = np.zeros_like(u)
    for k in range(0, len(u), every):
        cmd = law.step(tr.acc[k, [0, 2]][None, :], tr.spin[k:k + 1])[0]
        want[k + delay:] = cmd
    np.testing.assert_array_equal(u, want)
    np.testing.assert_array_equal(tr.control["damper2"]["u"], u)


def test_feedback_runs_many_washers_at_once_as_it_runs_one(amplitude):
    ds = [amplitude.design.replace(**F3_DESIGN, on=o, off=f) for o, f in ((4.0, 3.0), (6.0, 1.0), (5.0, 2.0))]
    together = simulate(amplitude, ds)
    for d, tr in zip(ds, together):
        alone = simulate(amplitude, d, options=SimOptions(worlds=1))[0]
        np.testing.assert_array_equal(tr.x, alone.x)
        np.testing.assert_array_equal(tr.control["damper1"]["u"], alone.control["damper1"]["u"])
    metrics = evaluate(amplitude, ds)
    assert [m.f3 for m in metrics] == [compute_metrics(tr).f3 for tr in together]
    assert len({round(m.f3, 6) for m in metrics}) == 3  # the thresholds act
