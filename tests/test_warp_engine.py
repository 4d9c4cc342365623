"""The warp engine (MuJoCo Warp, float32, here on Warp's CPU backend) against the C engine: every
shipped model's metrics, statuses and stepping margin on 8 designs (designs written, spin commanded,
dampers scheduled and measures taken on the device; tilted washer3d_floor designs and the
semi-active schedule included), the trust checks, the batching, the read-back.

Tolerances: 2e-4 relative on every finite metric (float32 with the drum angle wrapped measured
within 1.6e-4 of the C engine on these runs, spin_error_max the worst: it is a small difference of
two large speeds; the rest within 6e-5), the stepping margin within 0.1 % of M g fc. The 3D and
floor measures (Metrics.extra) that are zero or nearly so (the rocking of a symmetric tub, a
cabinet that barely slides) get twice float32's resolution at 1 m or 1 rad on top (2.4e-4 mm,
1.4e-5 deg; the worst seen 4e-5 mm and 8.5e-7 deg). Warp compiles its kernels once per
machine (about a minute cold, cached in ~/.cache/warp), so the runs are short and each model's
device batch is built once for the module."""

import dataclasses
import math
import json

import pytest

pytest.importorskip("mujoco_warp", reason="the warp engine's tests need the gpu extra (pip install -e '.[gpu]')")

from twin import Design, SimOptions, SpinProfile, evaluate, load_model, simulate  # noqa: E402
from twin.core.design import PRESETS  # noqa: E402
from twin.core.errors import ModelError  # noqa: E402
from twin.core.metrics import GRAVITY, Windows  # noqa: E402
from twin.model.twin_model import MODELS  # noqa: E402

SHORT = SpinProfile(duration_s=2.5)
SHORT_WINDOWS = Windows(transient=(0.0, 1.5), steady=(1.5, 2.5))
WARP = SimOptions(engine="warp")
REL = 2e-4
MARGIN = 1e-3
FLOOR = {"mm": 2 * 2.0 ** -23 * 1e3, "deg": 2 * 2.0 ** -23 * 180 / math.pi}


# Every shipped model the warp engine runs: all but the one it refuses (a feedback law for its dampers).
REFUSED = {"washer2d_feedback": "feedback law"}
WARP_MODELS = tuple(n for n in MODELS if n not in REFUSED)


@pytest.fixture(scope="module")
def models():
    return {name: load_model(name) for name in WARP_MODELS}


def across(twin, n: int = 8, seed: int = 0) -> list[Design]:
    return twin.space().spread(n, seed)


def assert_same(twin, new, old) -> None:
    m = twin.machine
    scale = m.machine_mass_kg * GRAVITY * m.friction
    assert [a.status for a in new] == [b.status for b in old]
    for a, b in zip(new, old):
        for f in dataclasses.fields(b):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if f.name == "extra":
                assert set(x) == set(y)
                for k, v in y.items():
                    if isinstance(v, float) and math.isfinite(v):
                        floor = FLOOR.get(k.rsplit("_", 1)[-1], 0.0)
                        assert abs(x[k] - v) <= REL * abs(v) + floor, (k, x[k], v)
                    else:
                        assert x[k] == v or (x[k] != x[k] and v != v), k
            elif not isinstance(y, float) or not math.isfinite(y):
                assert x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)), f.name
            elif f.name == "stepping_margin_N":
                assert abs(x - y) <= MARGIN * scale, (f.name, x, y)
            else:
                assert abs(x - y) <= REL * abs(y), (f.name, x, y, abs(x - y) / abs(y))


@pytest.mark.parametrize("name", WARP_MODELS)
def test_every_shipped_model_gives_the_c_engines_metrics(models, name):
    twin = models[name]
    designs = across(twin)
    old = evaluate(twin, designs, None, SHORT, SHORT_WINDOWS, SimOptions())
    new = evaluate(twin, designs, None, SHORT, SHORT_WINDOWS, WARP)
    assert all(m.status == "ok" for m in old)
    assert_same(twin, new, old)


def test_the_trust_checks_behave_as_on_the_c_engine(models):
    """A blow-up (k = 1e9) spoils only its own world; a motor too weak misses its speed; a step outside
    the envelope is repeated at half the step on the warp engine too."""
    twin = models["washer2d"]
    designs = [PRESETS["paper"], PRESETS["paper"].replace(k=1e9), PRESETS["paper-f3"]]
    new = simulate(twin, designs, None, SHORT, WARP)
    old = simulate(twin, designs, None, SHORT, SimOptions())
    assert [t.status for t in new] == [t.status for t in old] == ["ok", "diverged", "ok"]
    assert "unstable" in new[1].message
    weak = twin.machine.replace(motor_torque_limit_Nm=1.5)
    a = simulate(twin, designs[:1], weak, SHORT, WARP)[0]
    b = simulate(twin, designs[:1], weak, SHORT, SimOptions())[0]
    assert a.status == b.status == "speed_not_reached"
    still = SpinProfile(rpm=0, duration_s=2.5)  # a drum that does not turn: no motion, said as the C engine says it
    a, b = (evaluate(twin, designs[:1], None, still, SHORT_WINDOWS, o)[0] for o in (WARP, SimOptions()))
    assert a.status == b.status == "no_motion"
    assert a.message.split(" (span")[0] == b.message.split(" (span")[0]  # the same window named; its span is noise
    coarse = simulate(twin, designs[:1], None, SHORT, SimOptions(engine="warp", timestep_s=0.008))[0]
    ref = simulate(twin, designs[:1], None, SHORT, SimOptions(timestep_s=0.008))[0]
    assert coarse.status == ref.status
    assert coarse.step_check["reason"] == ref.step_check["reason"]
    assert abs(coarse.step_check["difference"] - ref.step_check["difference"]) < 1e-4


def test_chunks_stream_through_smaller_device_batches_in_order(models):
    """Ten designs in chunks of 3 through batches of 4 worlds: the results of one batch of 16, in order."""
    twin = models["washer2d"]
    designs = across(twin, 10, seed=5)
    small = evaluate(twin, designs, None, SHORT, SHORT_WINDOWS, SimOptions(engine="warp", worlds=4, chunk=3))
    whole = evaluate(twin, designs, None, SHORT, SHORT_WINDOWS, WARP)
    for a, b in zip(small, whole):  # bit for bit (NaN where both are NaN)
        x, y = json.dumps(dataclasses.asdict(a)), json.dumps(dataclasses.asdict(b))
        assert x == y


def test_a_field_mjwarp_shares_between_worlds_is_refused_by_name(models):
    """The torque limit's on/off (actuator_forcelimited) is one value for all worlds in MJWarp."""
    twin = models["washer2d"]
    weak = twin.machine.replace(motor_torque_limit_Nm=1.5)
    with pytest.raises(ModelError, match="actuator_forcelimited"):
        simulate(twin, [PRESETS["paper"]] * 2, [twin.machine, weak], SHORT, WARP)


def test_simulate_says_which_device_ran(capsys, tmp_path):
    from twin.cli import main

    out = tmp_path / "run.json"
    rc = main(["simulate", "--engine", "warp", "--duration", "2.5", "--transient", "0:1.5", "--steady", "1.5:2.5",
               "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "warp engine on cpu" in text or "warp engine on cuda" in text
    assert json.loads(out.read_text())["run"]["engine"] == "warp"


def test_device_batches_are_bounded_by_the_history_they_hold(models, monkeypatch):
    """A full-trajectory batch holds the sensor history of its worlds: it is bounded by the budget
    (here room for 5 worlds of a 12 s run); a metrics batch holds none, so only the device's batch
    size bounds it. The model with its device batches still pickles (they are dropped)."""
    from twin.sim import warp_engine

    twin = models["washer2d"]
    nstep = 2401
    per = nstep * (warp_engine.writer.base_for(twin, WARP, "full", twin.design, twin.machine).model.nsensordata + 2) * 4
    monkeypatch.setattr(warp_engine, "HISTORY_BYTES_CPU", 5 * per)
    monkeypatch.setattr(warp_engine, "device", lambda: "cpu")
    assert warp_engine.worlds_for(twin, WARP, "full", nstep) == 5
    assert warp_engine.worlds_for(twin, SimOptions(engine="warp", worlds=3), "full", nstep) == 3
    assert warp_engine.worlds_for(twin, WARP, "metrics", nstep) == warp_engine.WORLDS["cpu"]
    assert [warp_engine._worlds(n, 5) for n in (1, 3, 9)] == [5, 5, 5]  # at least MIN_WORLDS, within the budget
    assert [warp_engine._worlds(n, 4096) for n in (1, 9, 100, 5000)] == [8, 16, 128, 4096]
    import pickle

    assert pickle.loads(pickle.dumps(twin)).design == twin.design


def test_a_feature_mjwarp_lacks_is_refused_by_name(tmp_path):
    """MJWarp has no PGS solver: a model asking for it is refused, naming it, never run another way."""
    from twin.model.twin_model import TwinModel, models_dir

    xml = (models_dir() / "washer2d.xml").read_text().replace('integrator="RK4"', 'integrator="RK4" solver="PGS"')
    twin = TwinModel(xml, str(tmp_path / "pgs.xml"))
    with pytest.raises(ModelError, match="PGS"):
        simulate(twin, [PRESETS["paper"]], None, SHORT, WARP)
    assert simulate(twin, [PRESETS["paper"]], None, SHORT, SimOptions())[0].ok  # the C engine runs it


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_what_the_warp_engine_does_not_reproduce_is_refused_by_name(name):
    """A feedback law for controlled dampers (its command needs the run's sensors): refused, never
    run another way; evaluate refuses as simulate does."""
    twin = load_model(name)
    with pytest.raises(ModelError, match=REFUSED[name]):
        simulate(twin, [twin.design], None, SHORT, WARP)
    with pytest.raises(ModelError, match=REFUSED[name]):
        evaluate(twin, [twin.design], None, SHORT, SHORT_WINDOWS, WARP)


def test_a_machines_speed_loop_is_refused_by_name(tmp_path):
    """A machine's speed loop (speed_kp_Nms, speed_ki_Nm: the kernels command the model's own servo and
    wrap the drum's angle, which a PI loop's integral term reads), and a model whose XML draws twin's
    integral actuator: refused, naming them, by simulate and evaluate; never run as the plain servo."""
    from twin.model.twin_model import TwinModel

    twin = load_model("washer2d")
    for pi in (twin.machine.replace(speed_ki_Nm=240.0), twin.machine.replace(speed_kp_Nms=13.0)):
        with pytest.raises(ModelError, match="not a machine's speed loop"):
            simulate(twin, [twin.design], pi, SHORT, WARP)
        with pytest.raises(ModelError, match="not a machine's speed loop"):
            evaluate(twin, [twin.design], pi, SHORT, SHORT_WINDOWS, WARP)
    exported = TwinModel(twin.export_xml(twin.design, twin.machine.replace(speed_ki_Nm=240.0)), str(tmp_path / "pi.xml"))
    with pytest.raises(ModelError, match="integral actuator \\('twin_spin_integral'\\)"):
        simulate(exported, [exported.design], None, SHORT, WARP)


def test_optimize_refuses_an_engine_that_cannot_run_the_model_before_the_first_generation(capsys):
    """One line and exit 2, never a traceback logged from inside PyGAD's first generation."""
    from twin.cli import main

    assert main(["optimize", "--model", "washer2d_feedback", "--engine", "warp", "--population", "4",
                 "--generations", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "feedback law" in err and "Traceback" not in err


def test_a_wrong_write_on_the_device_is_caught_by_the_read_back(models, monkeypatch):
    """The sampled worlds of a batch are read back against the C engine's compiled models: a value
    written wrong (here every spring 1 % stiffer than the design says) stops the batch, naming it."""
    from twin.model import writer

    twin = models["washer2d"]
    original = writer.edit_arrays

    def stiffer(drawn, X, machine):
        out = original(drawn, X, machine)
        key = ("tendon", twin.contract.elements[0].name, "stiffness")
        out[key] = out[key] * 1.01
        return out

    monkeypatch.setattr(writer, "edit_arrays", stiffer)
    with pytest.raises(ModelError, match="tendon_stiffness"):
        evaluate(twin, across(twin, 3), None, SHORT, SHORT_WINDOWS, WARP)


def test_a_worlds_device_memory_does_not_grow_with_the_run(models):
    """A metrics batch keeps no history: a world's device memory is the same for a 2 s and a 20 s run."""
    from twin.sim import warp_engine

    twin = models["washer2d"]
    short, long = (warp_engine.memory_per_world(twin, WARP, s) for s in (2.0, 20.0))
    assert short == long > 0


def test_every_kind_of_profile_is_commanded_on_the_device(models):
    """The spin command and its feed-forward come from each world's profile parameters in a kernel:
    a ramp with a plateau, an up-hold-down and a measured table, in one batch, give the C engine's metrics."""
    twin = models["washer2d"]
    profiles = [SpinProfile(kind="ramp", duration_s=2.5, plateau_rpm=300.0, plateau_s=0.6),
                SpinProfile(kind="updown", duration_s=2.5, down_at_s=2.0),
                SpinProfile(kind="table", duration_s=2.5, times_s=(0.0, 0.4, 1.2, 2.5), rpms=(0.0, 250.0, 800.0, 800.0),
                            rpm=800.0)]
    designs = across(twin, 3)
    new = evaluate(twin, designs, None, profiles, SHORT_WINDOWS, WARP)
    old = evaluate(twin, designs, None, profiles, SHORT_WINDOWS, SimOptions())
    assert_same(twin, new, old)
