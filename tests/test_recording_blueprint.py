"""Every kind of recording opens ready to read: the stored blueprint names the timeline its views
read on, every view shows data on that timeline, and the 3D view is framed on the machine."""

import math

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb

from twin import load_model
from twin.core.errors import InputError
from twin.core.metrics import Windows
from twin.core.profiles import SpinProfile
from twin.recording import (GEN_TIMELINE, MEAS_TIMELINE, SIM_TIMELINE, RecordingReader, record_measurement,
                            record_optimization, record_simulation)
from twin.recording.files import RrdFile
from twin.recording.scene import ELEVATION, FILL, FOV_Y, extent
from twin.sim.simulation import simulate

from test_recording import _ga_inputs, _measurement

WINDOWS = Windows(transient=(0.0, 1.0), steady=(1.5, 2.0))
BEST_TAB = "Best design (timeline: sim_time)"


@pytest.fixture(scope="module")
def run2(twin_model):
    return simulate(twin_model, profile=SpinProfile(duration_s=2.0))[0]


@pytest.fixture(scope="module")
def files(twin_model, run2, tmp_path_factory):
    """One file of each kind the API writes, and the timeline each should open on."""
    d = tmp_path_factory.mktemp("bp")
    history, population, pareto = _ga_inputs()
    t, acc, x, z, rpm = _measurement(n=200)
    sweep = [dict(history[0], generation=0)]
    return {
        "simulation": (record_simulation(d / "sim.rrd", twin_model, run2, None, WINDOWS), SIM_TIMELINE),
        "optimisation": (record_optimization(d / "opt.rrd", history, run2, None, twin_model, WINDOWS, population),
                         GEN_TIMELINE),
        "nsga2": (record_optimization(d / "nsga2.rrd", history, run2, None, twin_model, WINDOWS, population, pareto,
                                      objective_names=("f1", "f2")), GEN_TIMELINE),
        "sweep": (record_optimization(d / "sweep.rrd", sweep, run2, None, twin_model, WINDOWS, population[:1]),
                  GEN_TIMELINE),
        "history only": (record_optimization(d / "hist.rrd", history), GEN_TIMELINE),
        "measurement": (record_measurement(d / "meas.rrd", t, acc, acc, x, z, rpm, truth=dict(t=t, x=x)),
                        MEAS_TIMELINE),
    }


@pytest.mark.parametrize("kind", ["simulation", "optimisation", "nsga2", "sweep", "history only", "measurement"])
def test_recording_opens_on_the_timeline_of_its_first_views(files, kind):
    path, timeline = files[kind]
    r = RecordingReader(path)
    assert r.time_panel_timeline == timeline
    views = r.views()
    assert views and views[0].timeline == timeline
    assert r.unreadable_views() == []
    for v in views:  # what unreadable_views checks, spelled out: data of every view on its timeline
        timelines = {tl for c in r.chunks if c.entity_path in r.shown(v) and not c.is_static
                     for tl in c.timeline_names}
        assert r.shown(v) and (v.timeline in timelines or (not timelines and v.kind != "TimeSeries")), v


def test_best_design_tab_says_its_timeline_and_reads_on_it(files):
    r = RecordingReader(files["optimisation"][0])
    assert BEST_TAB in r.view_names()
    best = [v for v in r.views() if v.origin.startswith("/best/")]
    assert {v.name for v in best} >= {"Machine (3D)", "Tub displacement [mm]", "Report"}
    assert {v.timeline for v in best} == {SIM_TIMELINE}
    assert {v.timeline for v in r.views()} - {SIM_TIMELINE} == {GEN_TIMELINE}
    assert "pick `sim_time` in the time panel" in r.text()
    # On the generation timeline the tab's scene stands at rest (the run's first pose), not without its tub.
    g, rest = r.column("best/world/tub", "Transform3D:translation", GEN_TIMELINE)
    _, run = r.column("best/world/tub", "Transform3D:translation", SIM_TIMELINE)
    assert g.tolist() == [0] and rest[0][0].tolist() == run[0][0].tolist() and len(run) == 401
    assert len(r.column("best/world/suspension/spring1", "LineStrips3D:strips", GEN_TIMELINE)[1]) == 1


def test_sweep_opens_on_its_population(files):
    r = RecordingReader(files["sweep"][0])
    assert [v.kind for v in r.views()][:4] == ["2D", "2D", "2D", "TextDocument"]
    for v in r.views()[:3]:  # framed on the unit box the planes are normalised to, whatever the points
        assert r.view_properties(v)["VisualBounds2D:range"] == [{"x_range": [-0.05, 1.05], "y_range": [-0.05, 1.05]}]
    assert r.text().startswith("# Population of generation 0: 6 designs")
    _, members = r.column("design_space/k_c/members", "Points2D:positions", GEN_TIMELINE)
    assert len(members) == 1 and len(members[0]) == 6


def test_a_wrong_or_missing_timeline_is_caught(tmp_path):
    """The check fails where the viewer would open empty charts: the issue's optimisation on sim_time."""
    layout = rrb.Horizontal(rrb.TimeSeriesView(origin="/fitness", name="Fitness"),
                            rrb.TimeSeriesView(origin="/nothing", name="Empty"),
                            rrb.TextDocumentView(origin="/report", name="Report"))
    for timeline in (SIM_TIMELINE, GEN_TIMELINE):
        with RrdFile(tmp_path / f"{timeline}.rrd", "recording", layout, timeline, "test") as rec:
            rec.send_columns("fitness", indexes=[rr.TimeColumn(GEN_TIMELINE, sequence=[0, 1, 2])],
                             columns=rr.Scalars.columns(scalars=[1.0, 2.0, 3.0]))
            rec.log("report", rr.TextDocument("static text"), static=True)
    wrong = RecordingReader(tmp_path / "sim_time.rrd").unreadable_views()
    assert wrong == ["view 'Fitness' (/fitness) on timeline sim_time: /fitness only on generation",
                     "view 'Empty' (/nothing): shows no entity of the recording"]
    assert RecordingReader(tmp_path / "generation.rrd").unreadable_views() == [
        "view 'Empty' (/nothing): shows no entity of the recording"]
    # A blueprint without a time panel (as recordings had before): the viewer picks a timeline itself.
    rec = rr.RecordingStream("twin")
    rec.save(tmp_path / "none.rrd", default_blueprint=rrb.Blueprint(rrb.TimeSeriesView(origin="/x", name="X")))
    rec.send_columns("x", indexes=[rr.TimeColumn(GEN_TIMELINE, sequence=[0, 1])],
                     columns=rr.Scalars.columns(scalars=[1.0, 2.0]))
    rec.flush()
    rec.disconnect()
    assert RecordingReader(tmp_path / "none.rrd").unreadable_views() == [
        "view 'X' (/x): no timeline named (time panel or tab title)"]


def test_genes_are_recorded_by_name_with_their_units(tmp_path):
    """A model's own variables (not the paper's six): one chart per unit, the population by name."""
    genes, units = ("k_r", "k_l", "fric", "x_l", "x_r"), {"k_r": "N/m", "k_l": "N/m", "x_l": "m", "x_r": "m"}
    rng = np.random.default_rng(1)
    history = [dict(generation=g, best_fitness=1.0 + g, mean_fitness=0.5, total_fitness=3.0, dead=0, evaluations=4,
                    best_design=dict(zip(genes, rng.uniform(0.1, 1.0, len(genes))))) for g in range(3)]
    population = [(rng.uniform(0.1, 1.0, (4, len(genes))), rng.uniform(1, 2, 4)) for _ in range(3)]
    r = RecordingReader(record_optimization(tmp_path / "g.rrd", history, population=population, units=units))
    assert {"Best k_r k_l [N/m]", "Best fric (no unit)", "Best x_l x_r [mm]"} <= r.view_names()
    assert {"/design_space/k_r_k_l/members", "/design_space/fric_x_l/members",
            "/design_space/x_r_k_r/members"} <= r.entities
    np.testing.assert_array_equal(r.series("best_design/x_l", GEN_TIMELINE)[1],
                                  [h["best_design"]["x_l"] * 1e3 for h in history])
    assert "| fric | " in r.text() and "| x_l [m] | " in r.text()
    assert r.unreadable_views() == []
    with pytest.raises(InputError, match=r"population\[0\]: designs must be \(n, 5\)"):
        record_optimization(tmp_path / "bad.rrd", history, population=[(np.zeros((4, 6)), np.ones(4))] * 3)


def test_simulation_report_takes_the_variables_units(twin_model, run2, tmp_path):
    text = RecordingReader(record_simulation(tmp_path / "u.rrd", twin_model, run2, None, WINDOWS,
                                             units={"k": "N/mm"})).text()
    assert "| k [N/mm] | 6155 |" in text and "| c [N s/m] | 308.6 |" in text


def _fill(position, target, lo, hi) -> float:
    """Largest share of the half field of view any corner of the box [lo, hi] takes, seen from position."""
    forward = (target - position) / np.linalg.norm(target - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])]) - position
    depth = corners @ forward
    return float(np.max(np.abs(corners @ np.stack([right, up], axis=1)) / depth[:, None]) / math.tan(FOV_Y / 2))


@pytest.mark.parametrize("name", ["washer2d", "washer3d", "washer2d_floor"])
def test_machine_fills_the_3d_view(name, tmp_path, files):
    twin = load_model(name)
    model = twin.compile()
    lo, hi = extent(model)
    assert np.all(hi - lo > 0.3) and np.all(hi - lo < 2.0)  # the machine, not the 2 m floor plane
    if name == "washer2d":
        r = RecordingReader(files["simulation"][0])
    else:
        traj = simulate(twin, profile=SpinProfile(duration_s=0.2))[0]
        r = RecordingReader(record_simulation(tmp_path / f"{name}.rrd", twin, traj, None, Windows((0, .1), (.1, .2))))
    (view,) = [v for v in r.views() if v.kind == "3D"]
    props = r.view_properties(view)
    position = np.array(props["EyeControls3D:position"][0])
    target = np.array(props["EyeControls3D:look_target"][0])
    np.testing.assert_allclose(target, (lo + hi) / 2, atol=1e-6)
    offset = position - target
    assert offset[0] == pytest.approx(0.0, abs=1e-6) and offset[1] < 0  # from the front: -y, looking +y
    assert math.atan2(offset[2], -offset[1]) == pytest.approx(ELEVATION, abs=1e-6)
    assert props["EyeControls3D:eye_up"][0] == [0.0, 0.0, 1.0]
    assert 0.7 < _fill(position, target, lo, hi) <= FILL + 0.05  # fills most of the view, all of it inside
