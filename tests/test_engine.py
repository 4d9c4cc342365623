"""twin.sim.engine against the one-model-per-design path: the same compiled models, the same results, and
one diverging design that spoils nothing but itself."""

import copy
import math
import pickle

import numpy as np
import pytest

from twin import Design, SimOptions, SpinProfile, evaluate, load_model, simulate

from twin.sim import engine
from twin.core.design import PRESETS
from twin.core.metrics import Windows
from twin.model.admissible import offset_acts
from twin.model.twin_model import MODELS, TwinModel, models_dir
from twin.sim.options import options_into

SHORT = SpinProfile(duration_s=2.5)
SHORT_WINDOWS = Windows(transient=(0.0, 1.5), steady=(1.5, 2.5))
OLD = SimOptions(engine="models")
# Worlds of 2 or 3 washers make several models (and a padded one) out of a handful of designs.
NEW = SimOptions(worlds=3)


@pytest.fixture(scope="module")
def models():
    return {name: load_model(name) for name in MODELS}


def across(twin: TwinModel, n: int = 5, seed: int = 0) -> list[Design]:
    return twin.space().spread(n, seed)


def machines_for(twin: TwinModel):
    """The model's machine, another (its unbalance moved along the drum where that acts), and one whose
    motor cannot hold the drum's speed (torque limit)."""
    m = twin.machine
    offset = 0.05 if offset_acts(twin) else m.unbalance_offset_m
    return [m, m.replace(group_mass_kg=m.group_mass_kg * 1.2, unbalance_mass_kg=1.1, unbalance_radius_m=0.21,
                         unbalance_angle_rad=2.0, unbalance_offset_m=offset, machine_mass_kg=m.machine_mass_kg + 8,
                         friction=0.35),
            m.replace(motor_torque_limit_Nm=1.5)]


def gravities(twin: TwinModel):
    return (None, True) if twin.contract.needs_gravity else (None, True, False)


def roll_model_xml() -> str:
    """washer2d_sidemotor with joint variables on its roll hinge (no shipped model drives a joint)."""
    xml = (models_dir() / "washer2d_sidemotor.xml").read_text()
    xml = xml.replace('<joint name="tub_roll" type="hinge" axis="0 -1 0"/>',
                      '<joint name="tub_roll" type="hinge" axis="0 -1 0" stiffness="40" damping="3" frictionloss="1"/>')
    xml = xml.replace('data="k_r k_l fric x_l zd cw"/>', 'data="k_r k_l fric x_l zd cw kr cr fr"/>')
    xml = xml.replace('<numeric name="twin:bounds:cw" data="1 10"/>',
                      '<numeric name="twin:bounds:cw" data="1 10"/>\n'
                      '    <text name="twin:var:kr" data="tub_roll.stiffness"/>\n'
                      '    <text name="twin:var:cr" data="tub_roll.damping"/>\n'
                      '    <text name="twin:var:fr" data="tub_roll.frictionloss"/>\n'
                      '    <numeric name="twin:bounds:kr" data="10 80"/>\n'
                      '    <numeric name="twin:bounds:cr" data="1 6"/>\n'
                      '    <numeric name="twin:bounds:fr" data="0.5 2"/>')
    return xml


@pytest.mark.parametrize("name", MODELS + ("roll-joint",))
def test_designs_written_into_the_compiled_model_equal_compiling_them(models, name):
    """Bit for bit, every MjModel array, across the gene ranges, two machines and the gravities."""
    twin = models.get(name) or TwinModel(roll_model_xml(), "roll-joint.xml")
    for gravity in gravities(twin):
        options = SimOptions(gravity=gravity)
        for detail in ("full", "metrics"):
            base = engine.base_for(twin, options, detail, twin.design, twin.machine)
            assert base.fast, base.notes
            designs = across(twin) + ([twin.design.replace(fric=0.0)] if "fric" in twin.variable_names else [])
            pairs = [(d, m) for d in designs for m in machines_for(twin)]  # fric 0: no friction solver
            wants = [twin.build(d, m, gravity, trim=base.trim)[1] for d, m in pairs]  # compiled once for both rounds
            for want in wants:
                options_into(want)
            for rnd in range(2):  # fresh copies of the base, then the same models written over again
                order = list(range(rnd, len(pairs))) + list(range(rnd))
                got = [base.design_model(*pairs[i]) for i in order]
                for model, i in zip(got, order):
                    assert engine.differences(model, wants[i]) == [], (gravity, detail, *pairs[i])
                base.release(got)


def compare(a, b, rel: float) -> None:
    """Two trajectories of the same run: statuses and messages equal, series to rel (0: bit for bit)."""
    assert (a.status, a.message, a.tension_note, a.rest_offset) == (b.status, b.message, b.tension_note, b.rest_offset)
    assert a.step_check == b.step_check
    series = {k: getattr(a, k) for k in ("t", "x", "z", "angle", "spin", "spin_command", "acc", "tension", "force")}
    series |= {f"extra {k}": v for k, v in a.extra.items()}
    assert set(a.extra) == set(b.extra)
    for key, x in series.items():
        y = getattr(b, key) if not key.startswith("extra") else b.extra[key[6:]]
        if rel == 0:
            np.testing.assert_array_equal(x, y, err_msg=key)
        else:
            np.testing.assert_allclose(x, y, rtol=0, atol=rel * max(np.abs(y).max(), 1e-30), err_msg=key)


def metrics_equal(a, b, rel: float) -> None:
    assert a.status == b.status
    for k, x in a.as_dict().items():
        y = b.as_dict()[k]
        if isinstance(x, float) and math.isnan(x):
            assert math.isnan(y), k
        elif rel == 0 or not isinstance(x, float):
            assert x == y, k
        else:
            assert x == pytest.approx(y, rel=rel, abs=1e-12), k


@pytest.mark.parametrize("name", MODELS)
def test_worlds_give_the_one_model_per_design_results(models, name):
    """simulate (complete trajectories) and evaluate (metrics only) on both engines. A constraint
    solver (the sidemotor's friction dampers) makes the worlds' results differ in the last digits."""
    twin = models[name]
    designs = across(twin, 7, seed=1)
    machines = [machines_for(twin)[i % 3] for i in range(len(designs))]
    rel = 1e-9 if engine.plan(twin).kind == "constraints" else 0
    assert engine.plan(twin, NEW).worlds == 3
    assert len(designs) >= 3 and all(not m.torque_limited for m in machines[:2]) and machines[2].torque_limited
    for a, b in zip(simulate(twin, designs, machines, SHORT, NEW), simulate(twin, designs, machines, SHORT, OLD)):
        compare(a, b, rel)
    new = evaluate(twin, designs, machines, SHORT, SHORT_WINDOWS, NEW)
    old = evaluate(twin, designs, machines, SHORT, SHORT_WINDOWS, OLD)
    for a, b in zip(new, old):
        metrics_equal(a, b, rel)


def test_the_default_worlds_hold_a_whole_chunk_and_match(twin_model):
    """The measured default (32 washers per model, two models for 64 designs) on the paper's model."""
    designs = [PRESETS["paper"]] + across(twin_model, 40, seed=2)
    assert engine.plan(twin_model).worlds == 32
    base = engine.base_for(twin_model, SimOptions(), "metrics", twin_model.design, twin_model.machine)
    assert base.model.ngeom == 0 and base.model.nlight == 0  # they take no part in its runs: left out
    new = evaluate(twin_model, designs, None, SHORT, SHORT_WINDOWS)
    old = evaluate(twin_model, designs, None, SHORT, SHORT_WINDOWS, OLD)
    for a, b in zip(new, old):
        metrics_equal(a, b, 0)


@pytest.mark.parametrize("name", ["washer2d", "washer2d_floor"])
def test_a_diverging_design_spoils_only_itself(models, name):
    """k = 1e9 in the middle of a batch: MuJoCo stops that design's model; only it is reported
    diverged (with the old path's message), its neighbours are the old path's bit for bit."""
    twin = models[name]
    designs = [PRESETS[p] for p in ("paper", "paper-f1", "paper-f2", "paper-f3")] + across(twin, 5, seed=3)
    designs.insert(4, PRESETS["paper"].replace(k=1e9))
    new = simulate(twin, designs, None, SHORT, SimOptions(worlds=5))
    old = simulate(twin, designs, None, SHORT, OLD)
    assert [t.status for t in new] == ["ok"] * 4 + ["diverged"] + ["ok"] * 5
    for a, b in zip(new, old):
        compare(a, b, 0)
    assert new[4].message.startswith("MuJoCo reset an unstable simulation")
    m = evaluate(twin, designs, None, SHORT, SHORT_WINDOWS, SimOptions(worlds=5))
    assert [x.status for x in m] == [t.status for t in new]


def test_contacts_with_several_masks_fall_back_to_one_world_per_model_visibly(models):
    floor = engine.plan(models["washer2d_floor"])  # one world per model is the measured choice there
    assert floor.worlds == 1 and floor.kind == "contacts" and "measured" in " ".join(floor.notes)
    assert engine.base_for(models["washer2d_floor"], SimOptions(), "metrics", models["washer2d_floor"].design,
                        models["washer2d_floor"].machine).model.ngeom == 9  # its feet and floor touch: kept
    xml = (models_dir() / "washer2d_floor.xml").read_text()
    xml = xml.replace('name="foot1" type="sphere" size="0.02" pos="0.27 0.27 0.02" contype="1" conaffinity="1"',
                      'name="foot1" type="sphere" size="0.02" pos="0.27 0.27 0.02" contype="2" conaffinity="3"')
    twin = TwinModel(xml, "two-masks.xml")
    p = engine.plan(twin)
    assert p.worlds == 1 and p.kind == "contacts" and "mask" in " ".join(p.notes)
    designs = across(twin, 3)
    for a, b in zip(simulate(twin, designs, None, SHORT), simulate(twin, designs, None, SHORT, OLD)):
        compare(a, b, 0)


def test_a_writer_that_disagrees_with_the_spec_path_is_not_used(monkeypatch):
    """The base checks the writer against the spec path once; a wrong writer means the spec path."""
    def no_sites(self, m, e):  # the anchor sites left where the base has them
        for key in [k for k in e.writes if k[0] == "site" and k[2] == "pos"]:
            del e.writes[key]
        original(self, m, e)

    original = engine.Base._write
    monkeypatch.setattr(engine.Base, "_write", no_sites)
    twin = load_model("washer2d")
    p = engine.plan(twin)
    # the read-back of the compiled model names what did not come out as written
    assert p.writer == "spec" and p.worlds == 1 and "spring1 vector" in " ".join(p.notes)
    designs = across(twin, 3)
    for a, b in zip(simulate(twin, designs, None, SHORT), simulate(twin, designs, None, SHORT, OLD)):
        compare(a, b, 0)


def test_step_check_repeats_and_progress_run_through_the_engine(twin_model):
    seen = []
    opts = SimOptions(check_step="always", chunk=3, worlds=2)
    new = simulate(twin_model, across(twin_model, 4), None, SHORT, opts, progress=seen.append)
    old = simulate(twin_model, across(twin_model, 4), None, SHORT, SimOptions(check_step="always", engine="models"))
    assert seen == [3, 1]
    for a, b in zip(new, old):
        assert a.step_check is not None and a.step_check == b.step_check
        compare(a, b, 0)


def test_engine_options_are_checked_and_the_model_still_pickles(twin_model):
    from twin.core.errors import InputError

    with pytest.raises(InputError, match="engine must be one of"):
        SimOptions(engine="gpu")
    with pytest.raises(InputError, match="worlds must be >= 1"):
        SimOptions(worlds=0)
    simulate(twin_model, profile=SHORT)
    again = pickle.loads(pickle.dumps(twin_model))
    assert again.xml == twin_model.xml and "_engine_bases" not in again.__dict__


@pytest.mark.parametrize("name", ["washer2d", "washer3d"])
def test_springs_carrying_the_weight_still_batch(models, name):
    """Under gravity the equilibrium-mode springs are shortened after compiling; the worlds, compiled
    from the base's spec, must hold those rest lengths, or they would not match and fall back."""
    twin = models[name]
    options = SimOptions(gravity=True, worlds=3)
    designs = across(twin, 4, seed=4)
    new = simulate(twin, designs, None, SHORT, options)
    base = engine.base_for(twin, options, "full", twin.design, twin.machine)
    assert base.carry and base.can_batch and base.notes == []
    for a, b in zip(new, simulate(twin, designs, None, SHORT, SimOptions(gravity=True, engine="models"))):
        compare(a, b, 0)


def test_the_engines_bases_live_as_long_as_their_model(twin_model):
    """The cache of compiled bases sits beside the engine, keyed weakly: a dropped model takes its bases."""
    import gc
    import weakref

    twin = TwinModel(twin_model.xml, twin_model.where)
    simulate(twin, profile=SHORT)
    assert twin in engine.BASES and engine.BASES[twin]
    gone = weakref.ref(twin)
    del twin
    gc.collect()
    assert gone() is None


@pytest.mark.parametrize("name", ["washer2d_sidemotor", "washer2d_semiactive", "washer3d_floor"])
def test_the_design_table_places_every_variable_and_machine_value(models, name):
    """Every declared variable and every machine value a design writes has a row naming its spec
    attribute, compiled array and index; a batch written as arrays (designs x values in, whole
    fields out) holds what writing each design alone gives."""
    from twin.model.design_table import DesignTable

    twin = models[name]
    base = engine.base_for(twin, SimOptions(), "metrics", twin.design, twin.machine)
    designs, machines = across(twin, 3), machines_for(twin)
    edits = [twin.edits(d, m) for d, m in zip(designs, machines)]
    table = DesignTable(base.model)
    rows = table.describe(edits[0].writes, edits[0].sources)
    named = {s for r in rows for s in r["set_by"]}
    assert set(twin.variable_names) <= named
    assert {"machine.group_mass_kg", "machine.unbalance_mass_kg", "machine.unbalance_radius_m",
            "machine.motor_torque_limit_Nm"} <= named
    assert all(r["field"] is None or r["index"] is not None for r in rows)
    arrays = table.arrays({k: np.array([e.writes[k] for e in edits]) for k in edits[0].writes}, len(edits))
    for i, e in enumerate(edits):
        one = copy.copy(base.model)
        table.write(one, e.writes)
        for f, arr in arrays.items():
            assert np.array_equal(arr[i], getattr(one, f)), f


@pytest.mark.parametrize("name", ["washer2d_sidemotor", "washer2d_semiactive", "washer3d_floor"])
def test_a_batch_of_designs_is_written_as_one_designs_edits(models, name):
    """writer.edit_arrays (designs x variables in, every compiled key's values out: what the warp
    engine writes on the device) holds what edits() gives each design alone, and refuses what it
    refuses (an impossible machine, named as edits names it)."""
    from twin.core.errors import InputError
    from twin.core.machine import FIELDS
    from twin.model import writer

    twin = models[name]
    designs, machines = across(twin, 3), machines_for(twin)
    X = np.array([d.as_tuple() for d in designs])
    M = {f: np.array([getattr(m, f) for m in machines], float) for f in FIELDS}
    arrays = writer.edit_arrays(twin.drawn, X, M)
    for i, (d, m) in enumerate(zip(designs, machines)):
        e = twin.edits(d, m)
        wanted = {k for k, x in e.writes.items() if k[0] != "numeric" and k[2] != "spec_pos"}
        assert wanted == set(arrays)
        for k in wanted:
            assert np.allclose(np.asarray(arrays[k][i], float), np.asarray(e.writes[k], float), rtol=1e-12, atol=1e-12), k
    light = dict(M, group_mass_kg=np.array([M["group_mass_kg"][0], 0.9, M["group_mass_kg"][2]]))
    with pytest.raises(InputError, match="is not more than the drum and unbalance"):
        writer.edit_arrays(twin.drawn, X, light)


def test_a_pi_drive_is_written_into_the_compiled_model_as_compiling_it():
    """A machine with a PI speed loop (the integral actuator in the layout, gains, a torque limit on the
    hinge): the written models equal the spec path's bit for bit; the worlds' results the one-model-per-
    design ones bit for bit; the batch writer holds what edits() gives; machines with and without integral
    action in one run are refused by name (they need models of two layouts)."""
    from twin.core.errors import InputError
    from twin.core.machine import FIELDS
    from twin.model import writer

    twin = load_model("washer2d_semiactive")  # its controlled dampers' actuators beside the drive's two
    m = twin.machine
    pi = [m.replace(speed_kp_Nms=13.0, speed_ki_Nm=240.0), m.replace(speed_ki_Nm=120.0, motor_torque_limit_Nm=20.0),
          m.replace(speed_kp_Nms=30.0, speed_ki_Nm=240.0, unbalance_mass_kg=1.4, motor_torque_limit_Nm=9.0)]
    base = engine.base_for(twin, SimOptions(), "full", twin.design, pi[0])
    assert base.fast and base.integral, base.notes
    designs = across(twin, 3)
    for d, mm in zip(designs, pi):
        model = base.design_model(d, mm)
        want = twin.build(d, mm, None, trim=base.trim)[1]
        options_into(want)
        assert engine.differences(model, want) == [], mm
        assert model.nu == twin.compile(d, m).nu + 1
    X = np.array([d.as_tuple() for d in designs])
    arrays = writer.edit_arrays(twin.drawn, X, {f: np.array([getattr(x, f) for x in pi], float) for f in FIELDS})
    for i, (d, mm) in enumerate(zip(designs, pi)):
        e = twin.edits(d, mm)
        for k in (k for k in e.writes if k[0] != "numeric" and k[2] != "spec_pos"):
            assert np.allclose(np.asarray(arrays[k][i], float), np.asarray(e.writes[k], float), rtol=1e-12), k
    for a, b in zip(simulate(twin, designs, pi, SHORT, NEW), simulate(twin, designs, pi, SHORT, OLD)):
        compare(a, b, 0)
        np.testing.assert_array_equal(a.drive_torque, b.drive_torque)
    with pytest.raises(InputError, match="all have, or all lack, integral action"):
        simulate(twin, designs[:2], [pi[0], m], SHORT, NEW)
