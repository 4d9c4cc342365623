"""MJCF as users write it: each file in tests/data/mjcf spells models/washer2d_sidemotor.xml another
way (a bracket body, a moved cabinet, a rotated <frame>, degrees and an euler sequence, <include>, a
mesh under meshdir, unnamed parts, default classes, a part put on with <asset><model> and <attach>,
<replicate>, a massless group body without <inertial>, a mass from <geom mass> under the default
inertiafromgeom, the tub's element sites in a <frame>). Plain MuJoCo must compile each to the same
world geometry (checked first); then twin must give the original's metrics for the model's own
design, for anchor variables set, and after an export round trip. Writes that cannot be
represented are refused by name."""

import pickle
from pathlib import Path

import mujoco
import numpy as np
import pytest

from twin import SimOptions, SpinProfile, evaluate
from twin.core.errors import ModelError
from twin.core.metrics import Windows
from twin.evaluation import backend
from twin.sim import engine
from twin.model.twin_model import TwinModel, load_model, models_dir

DATA = Path(__file__).parent / "data" / "mjcf"
ORIGINAL = models_dir() / "washer2d_sidemotor.xml"
VARIANTS = sorted(p.name for p in DATA.glob("*.xml"))
PROFILE = SpinProfile(rpm=600, tau_s=0.4, duration_s=1.5)
WINDOWS = Windows((0.0, 1.0), (1.0, 1.5))
KEYS = ("x_tr_max_mm", "z_tr_max_mm", "x_ss_amp_mm", "z_ss_amp_mm", "f3", "stepping_margin_N")
# Rotations and moved frames change the last bits of the site positions (~1e-16 m): metrics agree to
# ~1e-14 relative; 1e-9 leaves room for the solver's iterations, and a frame error (1e-7 m and up)
# moves them by more.
REL = 1e-9
SET = {"x_l": 0.12, "zd": 0.2}
# <replicate> names its copies by index: the sites those variants call otherwise
RENAMED = {"replicate.xml": {"shock_anchor0": "shock_r_anchor", "shock_anchor1": "shock_l_anchor",
                             "shock_tub0": "shock_r_tub", "shock_tub1": "shock_l_tub"}}


def world(model: mujoco.MjModel, renamed: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """What the physics sees at qpos0: site positions (by name, or as renamed), tendons, the bodies'
    mass and inertia in the world, joints and options (bodies compared as a sorted set of the
    massive ones: a bracket body has no mass)."""
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    mujoco.mj_tendon(model, d)
    renamed = renamed or {}
    out = {f"site {renamed.get(model.site(i).name, model.site(i).name)}": d.site_xpos[i] for i in range(model.nsite)}
    for i in range(model.ntendon):
        for f in ("stiffness", "damping", "frictionloss", "lengthspring", "solref_fri", "solimp_fri"):
            out[f"tendon {model.tendon(i).name} {f}"] = getattr(model, "tendon_" + f)[i]
        out[f"tendon {model.tendon(i).name} length"] = d.ten_length[i]
    moving = [b for b in range(1, model.nbody) if model.body_mass[b] > 0]
    out["bodies"] = np.array(sorted((float(model.body_mass[b]), *np.round(d.xipos[b], 12),
                                     *np.round(model.body_inertia[b], 12)) for b in moving))
    for f in ("qpos0", "dof_damping", "dof_frictionloss", "jnt_stiffness", "jnt_type", "dof_parentid"):
        out[f] = getattr(model, f)
    out["joint axes"] = d.xaxis
    out["options"] = np.array([model.opt.timestep, model.opt.integrator, *model.opt.gravity])
    return out


def metrics(twin: TwinModel, design=None):
    m = evaluate(twin, [design or twin.design], twin.machine, PROFILE, WINDOWS)[0]
    assert m.status == "ok", m.status
    return m


def same(a, b):
    for k in KEYS:
        x, y = getattr(a, k), getattr(b, k)
        assert abs(x - y) <= REL * max(abs(y), 1.0), (k, x, y)


@pytest.fixture(scope="module")
def original():
    twin = load_model(ORIGINAL)
    return twin, metrics(twin), metrics(twin, twin.design.replace(**SET))


@pytest.mark.parametrize("name", VARIANTS)
def test_variant_compiles_to_the_originals_world(name):
    a = world(mujoco.MjSpec.from_file(str(ORIGINAL)).compile())
    b = world(mujoco.MjSpec.from_file(str(DATA / name)).compile(), RENAMED.get(name))
    assert set(a) == set(b)
    for k in a:
        assert np.shape(a[k]) == np.shape(b[k]) and np.allclose(a[k], b[k], rtol=1e-12, atol=1e-12), k


@pytest.mark.parametrize("name", VARIANTS)
def test_variant_gives_the_originals_metrics(name, original, tmp_path, monkeypatch):
    twin0, own0, set0 = original
    monkeypatch.chdir(tmp_path)  # no reference may resolve against the working directory
    twin = load_model(DATA / name)
    assert twin.variable_names == twin0.variable_names
    assert np.allclose(twin.design.as_tuple(), twin0.design.as_tuple(), rtol=1e-12, atol=1e-12)
    same(metrics(twin), own0)
    assert engine.plan(twin).writer == "compiled"  # designs written into the compiled model, many per model
    design = twin.design.replace(**SET)
    same(metrics(twin, design), set0)
    path = tmp_path / "exported.xml"
    path.write_text(twin.export_xml(design))
    exported = load_model(path)
    same(metrics(exported), set0)


def test_references_resolve_against_the_models_folder(original, tmp_path, monkeypatch):
    """A file of the same name in the working directory is never read instead; a worker that
    unpickles the model (Dask) needs no files at all."""
    twin0, own0, _ = original
    (tmp_path / "parts").mkdir()
    decoy = (DATA / "parts" / "suspension.xml").read_text().replace('stiffness="6000"', 'stiffness="3000"')
    (tmp_path / "parts" / "suspension.xml").write_text(decoy)
    motor = (DATA / "parts" / "motor.xml").read_text()
    (tmp_path / "parts" / "motor.xml").write_text(motor.replace('mass="6"', 'mass="3"'))  # a valid model: it would run
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "motor_case.obj").write_text("not a mesh\n")
    monkeypatch.chdir(tmp_path)
    for name in ("include.xml", "meshdir.xml", "attach.xml"):
        twin = load_model(DATA / name)
        same(metrics(twin), own0)
        moved = pickle.loads(pickle.dumps(twin))
        same(metrics(moved), own0)
        got = backend.evaluate_chunk(twin.xml, twin.where, backend._design_array([twin.design]),
                                     backend._machine_array([twin.machine]), PROFILE, WINDOWS, SimOptions(),
                                     twin.files)[0]  # what a Dask worker runs
        same(got, own0)


def test_a_missing_reference_is_named(tmp_path):
    xml = (DATA / "include.xml").read_text()
    (tmp_path / "m.xml").write_text(xml)
    with pytest.raises(ModelError, match=r"<include> file 'parts/suspension.xml' not found .*model's folder"):
        load_model(tmp_path / "m.xml")
    (tmp_path / "a.xml").write_text((DATA / "attach.xml").read_text())
    with pytest.raises(ModelError, match=r"<model> motor_part file 'parts/motor.xml' not found .*model's folder"):
        load_model(tmp_path / "a.xml")


def test_geoms_that_give_a_body_its_mass_stay_in_the_engines_model():
    """The engine leaves out geoms nothing can touch, but never one a body's mass comes from."""
    twin = load_model(DATA / "geom_mass.xml")
    model = engine.base_for(twin, SimOptions(), "metrics", twin.design, twin.machine).model
    assert [model.geom(i).name for i in range(model.ngeom)] == ["motor_case"]
    assert model.body("motor").mass[0] == 6.0


def edit(xml: str, old: str, new: str) -> str:
    assert old in xml, old
    return xml.replace(old, new, 1)


def test_a_site_shared_by_two_elements_moved_by_one_is_refused():
    xml = edit(ORIGINAL.read_text(), '<site site="shock_l_anchor"/>', '<site site="shock_r_anchor"/>')
    xml = edit(xml, '<text name="twin:var:zd" data="shock_r.anchor_z*-1 shock_l.anchor_z*-1"/>',
               '<text name="twin:var:zd" data="shock_r.anchor_z*-1"/>')
    with pytest.raises(ModelError, match="anchor site 'shock_r_anchor' is shared by shock_r, shock_l"):
        TwinModel(xml, "shared.xml")


def test_a_dead_band_a_springlength_variable_would_collapse_is_refused():
    xml = edit(ORIGINAL.read_text(), 'springlength="0.1215"', 'springlength="0.118 0.125"')
    xml = edit(xml, '<text name="twin:var:k_l" data="hanger_l.stiffness"/>',
               '<text name="twin:var:k_l" data="hanger_l.springlength"/>')
    with pytest.raises(ModelError, match=r"k_l.*hanger_l.springlength.*dead band"):
        TwinModel(xml, "band.xml")


def test_unnamed_joints_keep_their_own_values_in_the_export(tmp_path):
    xml = ORIGINAL.read_text()
    for j, d in (("tub_x", 3.0), ("tub_z", 5.0), ("tub_roll", 0.7)):
        xml = edit(xml, f'<joint name="{j}" ', f'<joint damping="{d}" ')
    twin = TwinModel(xml, "unnamed.xml")
    (tmp_path / "e.xml").write_text(twin.export_xml())
    got = load_model(tmp_path / "e.xml").compile()
    assert np.array_equal(got.dof_damping, twin.compile().dof_damping)
    assert sorted(got.dof_damping[:3]) == [0.7, 3.0, 5.0]


def test_a_write_that_does_not_come_out_as_asked_stops_the_run(original, monkeypatch):
    """The compiled model is read back: a wrong anchor write is a bug, never a result."""
    from twin.model import twin_model as model_mod

    twin = load_model(DATA / "bracket.xml")
    monkeypatch.setattr(model_mod.AnchorFrame, "body_pos_for", lambda self, w: self.body_axes.T @ w)
    monkeypatch.setattr(model_mod.AnchorFrame, "spec_pos_for", lambda self, w: self.body_axes.T @ w)
    with pytest.raises(ModelError, match=r"does not hold what twin wrote \(hanger_l vector .*bug in twin"):
        twin.compile(twin.design.replace(x_l=0.12))


def test_a_converged_rest_pose_far_from_the_drawn_one_is_reported_as_such():
    xml = edit(ORIGINAL.read_text(), 'springlength="0.151"', 'springlength="0.9"')
    xml = edit(xml, 'springlength="0.1215"', 'springlength="0.9"')
    twin = TwinModel(xml, "long.xml")
    with pytest.raises(ModelError, match=r"rests .* from the drawn pose .*converged equilibrium"):
        twin.rest_pose(twin.compile())


def test_an_asymmetric_forcerange_runs_as_written():
    xml = (models_dir() / "washer2d.xml").read_text()
    xml = edit(xml, '<velocity name="spin" joint="drum_spin" kv="100"/>',
               '<velocity name="spin" joint="drum_spin" kv="100" forcerange="-5 40"/>')
    twin = TwinModel(xml, "asym.xml")
    assert twin.compile().actuator_forcerange[0].tolist() == [-5.0, 40.0]
    # a machine with another limit scales both sides (the limit is the smaller side)
    assert twin.compile(machine=twin.machine.replace(motor_torque_limit_Nm=10.0)).actuator_forcerange[0].tolist() \
        == [-10.0, 80.0]


def test_an_unnamed_tendon_twin_needs_no_name_for_runs_and_exports_as_its_named_twin(tmp_path):
    extra = '<fixed {}stiffness="400" springlength="0"><joint joint="tub_x" coef="1"/></fixed>\n  </tendon>'
    xml = ORIGINAL.read_text()
    named = TwinModel(edit(xml, "</tendon>", extra.format('name="x_spring" ')), "named.xml")
    unnamed = TwinModel(edit(xml, "</tendon>", extra.format("")), "unnamed.xml")
    a = metrics(named)
    same(metrics(unnamed), a)
    (tmp_path / "e.xml").write_text(unnamed.export_xml())
    same(metrics(load_model(tmp_path / "e.xml")), a)
    assert a.f3 != metrics(load_model(ORIGINAL)).f3  # the extra spring acts


def test_the_export_writes_the_friction_solref_that_ran_exactly():
    xml = ORIGINAL.read_text().replace('solreffriction="0.002 1"', 'solreffriction="0.0016180339887498949 1"')
    text = TwinModel(xml, "s.xml").export_xml()
    assert 'solreffriction="0.001618033988749895 1.0"' in text  # repr: every bit
    assert 'solimpfriction="0.9 0.95 0.001 0.5 2.0"' in text


@pytest.mark.parametrize("command", ["optimize", "simulate"])
def test_an_export_that_cannot_be_written_stops_the_command_before_the_work(command, monkeypatch, tmp_path, capsys):
    """The export is made before the run (simulate) or tried on the base design first (optimize): a
    model twin cannot export is refused in one line before any design runs, never after the work."""
    import twin.studies.optimize as optimize_mod
    from twin.cli import main
    from twin.sim import simulation

    def cannot(*args, **kwargs):
        raise ModelError("the export's sites do not line up with the model's; this is a bug in twin")

    ran = []
    monkeypatch.setattr(TwinModel, "export_xml", cannot)
    monkeypatch.setattr(optimize_mod, "optimize", lambda *a, **k: ran.append(a))
    monkeypatch.setattr(simulation, "simulate", lambda *a, **k: ran.append(a))
    out = tmp_path / "best.xml"
    extra = ["--population", "4", "--generations", "1", "--quiet"] if command == "optimize" else []
    assert main([command, "--model", str(ORIGINAL), "--export", str(out), *extra]) == 2
    assert ran == [] and not out.exists()
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith("this is a bug in twin")
