"""Answers a user can trust: every engine feature a one-line XML edit adds either acts as the physics
says or is refused by name; every force on the cabinet is counted; the drum's real speed and the
step are checked; masses and the model's own settings are the ones that run."""

import math
import re

import mujoco
import numpy as np
import pytest

from twin import Machine, SimOptions, SpinProfile, TwinModel, evaluate, simulate
from twin.core.errors import InputError, ModelError
from twin.model.twin_model import default_model_path, models_dir
from twin.sim.simulation import spin_control

XML = default_model_path().read_text()
PROFILE = SpinProfile(duration_s=6.0)


def edit(xml: str, old: str, new: str) -> str:
    assert old in xml, old
    return xml.replace(old, new, 1)


# Friction is validated with RK4 at 0.5 ms and solreffriction 2 ms (scripts/friction_convergence.py);
# at RK4 5 ms the step check refuses it (step_not_converged), tested below.
FRICTION_OPTION = ('timestep="0.005" integrator="RK4"', 'timestep="0.0005" integrator="RK4"')


def metrics(xml: str, **kw):
    from twin.core.metrics import Windows

    twin = TwinModel(xml, "edited.xml")
    return evaluate(twin, [twin.design], twin.machine, PROFILE, Windows((0.0, 3.0), (4.5, 6.0)), **kw)[0]


BASE_KEYS = ("x_tr_max_mm", "z_tr_max_mm", "x_ss_amp_mm", "z_ss_amp_mm", "stepping_margin_N")

# (label, old text, new text, what must happen): "acts" = the result changes, ok; a status name =
# the run is not ok with that status; "refused:TEXT" = ModelError naming TEXT.
EDITS = [
    ("joint damping", '<joint name="tub_x" type="slide" axis="1 0 0"/>',
     '<joint name="tub_x" type="slide" axis="1 0 0" damping="500"/>', "acts"),
    ("joint stiffness", '<joint name="tub_x" type="slide" axis="1 0 0"/>',
     '<joint name="tub_x" type="slide" axis="1 0 0" stiffness="3000"/>', "acts"),
    ("joint frictionloss", '<joint name="tub_x" type="slide" axis="1 0 0"/>',
     '<joint name="tub_x" type="slide" axis="1 0 0" frictionloss="30" solreffriction="0.002 1"/>', "acts"),
    ("joint armature", '<joint name="tub_x" type="slide" axis="1 0 0"/>',
     '<joint name="tub_x" type="slide" axis="1 0 0" armature="2"/>', "refused:armature on tub joint 'tub_x'"),
    ("tendon limits (bump stop)", '<spatial name="spring1" stiffness="6155" damping="0"',
     '<spatial name="spring1" stiffness="6155" damping="0" limited="true" range="0.200 0.2075"', "acts"),
    ("tendon frictionloss", '<spatial name="damper1" stiffness="0" damping="308.6"',
     '<spatial name="damper1" stiffness="0" damping="308.6" frictionloss="40" solreffriction="0.002 1"', "acts"),
    ("tendon preload (equilibrium mode)", '<spatial name="spring1" stiffness="6155" damping="0"',
     '<spatial name="spring1" stiffness="6155" damping="0" springlength="0.15"',
     "refused:twin:rest_length equilibrium sets the springs' rest lengths"),
    ("tendon polynomial stiffness", '<spatial name="spring1" stiffness="6155"',
     '<spatial name="spring1" stiffness="6155 0 2e7"', "acts"),
    ("equality", "</tendon>", '</tendon><equality><joint name="lock_x" joint1="tub_x"/></equality>', "acts"),
    ("option gravity", 'gravity="0 0 0"', 'gravity="0 0 -9.81"', "acts"),
    ("option timestep", 'timestep="0.005"', 'timestep="0.0025"', "acts"),
    ("option timestep and integrator", 'timestep="0.005" integrator="RK4"', 'timestep="0.02" integrator="Euler"',
     "diverged|step_not_converged"),
    ("actuator gear", '<velocity name="spin" joint="drum_spin" kv="100"/>',
     '<velocity name="spin" joint="drum_spin" kv="100" gear="1.25"/>', "acts"),
    ("actuator ctrlrange", '<velocity name="spin" joint="drum_spin" kv="100"/>',
     '<velocity name="spin" joint="drum_spin" kv="100" ctrlrange="0 50"/>', "speed_not_reached"),
    ("actuator forcerange", '<velocity name="spin" joint="drum_spin" kv="100"/>',
     '<velocity name="spin" joint="drum_spin" kv="100" forcerange="-5 5"/>', "speed_not_reached"),
    ("inertiafromgeom", 'inertiafromgeom="false"', 'inertiafromgeom="true"',
     'refused:inertiafromgeom="true"> makes MuJoCo compute every mass'),
]


@pytest.fixture(scope="module")
def base():
    return metrics(XML)


@pytest.mark.parametrize("label, old, new, expect", EDITS, ids=[e[0] for e in EDITS])
def test_every_xml_edit_acts_or_is_refused_by_name(base, label, old, new, expect):
    xml = edit(XML, old, new)
    if "frictionloss" in new:
        xml = edit(xml, *FRICTION_OPTION)
    if expect.startswith("refused:"):
        with pytest.raises(ModelError) as e:  # at load, or when the shipped rig machine is applied
            twin = TwinModel(xml, "edited.xml")
            twin.compile(twin.design, Machine.load(models_dir() / "rig.json", base=twin.machine))
        assert expect.split(":", 1)[1] in str(e.value) and "\n" not in str(e.value)
        return
    m = metrics(xml)
    if expect == "acts":
        assert m.status == "ok", (label, m.status)
        changed = [k for k in BASE_KEYS if not math.isclose(getattr(m, k), getattr(base, k), rel_tol=1e-6)]
        assert changed, f"{label}: the result did not change"
    else:
        assert re.fullmatch(expect, m.status), (label, m.status)


def test_friction_at_an_unvalidated_step_is_refused_not_returned():
    xml = edit(XML, '<spatial name="damper1" stiffness="0" damping="308.6"',
               '<spatial name="damper1" stiffness="0" damping="308.6" frictionloss="40" solreffriction="0.002 1"')
    m = metrics(xml)
    assert m.status == "step_not_converged" and math.isnan(m.x_ss_amp_mm)
    tr = simulate(TwinModel(xml, "f.xml"), profile=PROFILE)[0]
    assert "friction loss is validated at dt <= 0.0005 s (rk4), not 0.005 s" in tr.message
    assert tr.message.endswith("use a timestep <= 0.0005 s (validated)")  # every suggestion inside the envelope


@pytest.mark.parametrize("old, new, options, named", [
    # MuJoCo's default solref is 12 % off at any step: the half-step repeat cannot see it
    ('frictionloss="45" solreffriction="0.002 1"', 'frictionloss="45"', dict(timestep_s=0.0005, integrator="rk4"),
     'tendon shock_r solreffriction "0.02 1"'),
    ('frictionloss="45" solreffriction="0.002 1"', 'frictionloss="45" solreffriction="0.002 0.5"', {},
     'solreffriction "0.002 0.5"'),
    ('frictionloss="45" solreffriction="0.002 1"', 'frictionloss="45" solreffriction="0.002 1" solimpfriction="0.5 0.9 0.01"',
     {}, "solimpfriction"),
    ("", "", dict(integrator="euler"), "not with the euler integrator"),
])
def test_friction_outside_what_was_validated_is_refused_before_it_runs(old, new, options, named):
    xml = (models_dir() / "washer2d_sidemotor.xml").read_text()
    xml = xml.replace(old, new) if old else xml
    with pytest.raises(InputError) as e:
        simulate(TwinModel(xml, "f.xml"), profile=SpinProfile(duration_s=1.0), options=SimOptions(**options))
    assert named in str(e.value) and "\n" not in str(e.value)
    assert "0.02 " not in str(e.value).split(":")[-1]  # the fix it names lies inside the envelope


def test_gear_is_followed_not_mistaken_for_speed(base):
    m = metrics(edit(XML, 'kv="100"/>', 'kv="100" gear="1.25"/>'))
    assert m.spin_rpm_steady == pytest.approx(base.spin_rpm_steady, abs=0.5)  # the drum really turns at the command
    assert m.x_ss_amp_mm == pytest.approx(base.x_ss_amp_mm, rel=2e-3)


def _independent_margin(xml: str, machine: Machine) -> float:
    """The stepping margin from MuJoCo's own generalised forces: on the tub's slides, the force from
    the cabinet is qfrc_passive + qfrc_constraint (+ actuator, zero there), stepped here with mj_step."""
    twin = TwinModel(xml, "stops.xml")
    model = twin.compile(twin.design, machine)
    model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    data = mujoco.MjData(model)
    prof = PROFILE
    nstep = int(round(prof.duration_s / model.opt.timestep)) + 1
    t_mid = (np.arange(nstep) + 0.5) * model.opt.timestep
    ctrl = spin_control(model, prof, t_mid)
    dx, dz = model.jnt_dofadr[model.joint("tub_x").id], model.jnt_dofadr[model.joint("tub_z").id]
    worst = math.inf
    for i in range(nstep):
        data.ctrl[0] = ctrl[i]
        mujoco.mj_forward(model, data)
        f = data.qfrc_passive + data.qfrc_constraint
        f_hor, f_ver = -f[dx], f[dz]  # on the cabinet: the opposite; f_ver positive downward
        worst = min(worst, (f_ver + machine.machine_mass_kg * 9.81) * machine.friction - abs(f_hor))
        mujoco.mj_step(model, data)
    return worst


@pytest.mark.parametrize("label, old, new", [
    ("bump stops", '<spatial name="spring1" stiffness="6155" damping="0"',
     '<spatial name="spring1" stiffness="6155" damping="0" limited="true" range="0.200 0.2075"'),
    ("joint damping", '<joint name="tub_x" type="slide" axis="1 0 0"/>',
     '<joint name="tub_x" type="slide" axis="1 0 0" damping="500"/>'),
    ("joint equality", "</tendon>", '</tendon><equality><joint name="lock" joint1="tub_z"/></equality>'),
])
def test_the_cabinet_force_counts_every_coupling(label, old, new):
    xml = edit(XML, old, new)
    machine = Machine()
    twin = TwinModel(xml, "stops.xml")
    from twin.core.metrics import Windows

    got = evaluate(twin, [twin.design], machine, PROFILE, Windows((0.0, 3.0), (4.5, 6.0)),
                   options=SimOptions(check_step="never"))[0]
    assert got.status == "ok"
    assert got.stepping_margin_N == pytest.approx(_independent_margin(xml, machine), abs=1e-6)


def test_a_motor_that_cannot_reach_the_speed_is_reported():
    twin = TwinModel(edit(XML, 'kv="100"/>', 'kv="100" ctrlrange="0 100"/>'), "slow.xml")
    tr = simulate(twin, profile=SpinProfile(rpm=1400))[0]
    assert tr.status == "speed_not_reached" and re.search(r"reached 95\d\.\d rpm of 139\d", tr.message), tr.message
    assert not np.isfinite(evaluate(twin, [twin.design], profile=SpinProfile(rpm=1400))[0].x_ss_amp_mm)


def test_a_step_outside_the_validated_envelope_is_checked_and_refused(twin_model):
    ok = simulate(twin_model)[0]
    assert ok.ok and ok.step_check is None  # the default is inside the envelope: no repeat
    coarse = simulate(twin_model, options=SimOptions(timestep_s=0.0095))[0]
    assert coarse.status in ("step_not_converged", "diverged") and coarse.message
    fine = simulate(twin_model, options=SimOptions(timestep_s=0.0025, check_step="always"))[0]
    assert fine.ok and fine.step_check["difference"] < 0.005


def test_masses_that_do_not_compile_as_requested_are_refused():
    # boundmass raises the tiny unbalance's mass at compile time: the machine asked for would not run.
    xml = edit(XML, 'inertiafromgeom="false"', 'inertiafromgeom="false" boundmass="1"')
    twin = TwinModel(xml, "bound.xml")
    with pytest.raises(ModelError, match="unbalance_mass_kg 1 instead of 0.712"):
        twin.compile(twin.design, Machine())


def test_the_models_own_options_run_and_export_writes_what_ran(tmp_path):
    xml = edit(XML, 'timestep="0.005" integrator="RK4" gravity="0 0 0"',
               'timestep="0.0025" integrator="RK4" gravity="0 0 -9.81"')
    twin = TwinModel(xml, "own.xml")
    tr = simulate(twin, profile=PROFILE)[0]
    assert tr.dt == 0.0025 and tr.ok
    assert np.allclose(twin.compile().opt.gravity, [0, 0, -9.81])
    # --no-gravity overrides the model; --export then writes gravity off and the rest lengths that ran.
    exported = twin.export_xml(gravity=False)
    again = TwinModel(exported, "again.xml")
    assert again.options.gravity == (0.0, 0.0, 0.0) and again.options.timestep_s == 0.0025
    text = twin.export_xml()
    on = TwinModel(text, "on.xml")
    m_on, ran = on.compile(), twin.compile()
    i = ran.tendon("spring1").id
    assert ran.tendon_lengthspring[i][0] < 0.2042  # the springs carry the weight
    assert np.array_equal(m_on.tendon_lengthspring[i], ran.tendon_lengthspring[i])  # reloaded, the same run
    assert f"spring1 {float(ran.tendon_lengthspring[i][0])!r} m" in text  # and the file says what ran


@pytest.mark.parametrize("engine", ["worlds", "models"])
def test_the_step_check_reruns_on_the_runner_it_is_given(twin_model, engine):
    """check_steps repeats the runs at half the step with the runner passed in, and judges by it."""
    import dataclasses

    from twin.sim import checks, rollout
    from twin.sim.simulation import RUNNERS, simulate

    profile = SpinProfile(duration_s=2.5)
    options = SimOptions(engine=engine, check_step="always")
    trajs = simulate(twin_model, profile=profile, options=dataclasses.replace(options, check_step="never"))
    models = rollout.build_models(twin_model, [twin_model.design], [twin_model.machine], options)
    calls = []

    def runner(twin, designs, machines, profiles, opts):
        calls.append(opts)
        return RUNNERS[engine](twin, designs, machines, profiles, opts)

    checks.check_steps(twin_model, trajs, models, [profile], options, runner)
    assert [(c.timestep_s, c.check_step, c.engine) for c in calls] == [
        (twin_model.options.timestep_s / 2, "never", engine)]
    assert trajs[0].step_check["reason"] == "check_step always" and trajs[0].ok
