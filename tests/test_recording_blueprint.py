"""Every kind of recording opens ready to read: the stored blueprint names the timeline its views
read on, every view shows data on that timeline, and the 3D view is framed on the machine."""

import contextlib
import math
import re

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb

from twin import load_model
from twin.core.errors import InputError
from twin.core.metrics import Windows
from twin.core.profiles import SpinProfile
from twin.recording import (GEN_TIMELINE, MEAS_TIMELINE, SIM_TIMELINE, SWEEP_TIMELINE, RecordingReader,
                            record_measurement, record_optimization, record_simulation)
from twin.recording import charts
from twin.recording.files import RrdFile
from twin.recording.scene import ELEVATION, FILL, FOV_Y, extent
from twin.sim.simulation import simulate

from test_recording import _ga_inputs, _measurement

WINDOWS = Windows(transient=(0.0, 1.0), steady=(1.5, 2.0))
BEST_TAB = "Best design"


@pytest.fixture(scope="module")
def run2(twin_model):
    return simulate(twin_model, profile=SpinProfile(duration_s=2.0))[0]


@pytest.fixture(scope="module")
def semi():
    """A 2 s run-up of the semi-active model: its schedule (on at 40, off at 250 rpm) acts in the first 0.6 s."""
    twin = load_model("washer2d_semiactive")
    return twin, simulate(twin, profile=SpinProfile(duration_s=2.0))[0]


@pytest.fixture(scope="module")
def floor3d():
    """Half a second of the whole machine on its feet, laundry towards the front (it rocks, hardly walks)."""
    twin = load_model("washer3d_floor")
    machine = twin.machine.replace(unbalance_offset_m=-0.15)
    return twin, simulate(twin, machines=[machine], profile=SpinProfile(duration_s=0.5))[0]


@pytest.fixture(scope="module")
def files(twin_model, run2, semi, floor3d, tmp_path_factory):
    """One file of each kind the API writes, and the timeline each should open on."""
    d = tmp_path_factory.mktemp("bp")
    history, population, pareto = _ga_inputs()
    t, acc, x, z, rpm = _measurement(n=200)
    sweep = [dict(history[0], generation=0)]
    refs = {"twin through the chain": dict(t=t, x=x, z=z, rpm=rpm), "twin exact": dict(t=t, x=x, z=z, rpm=rpm)}
    return {
        "semi-active": (record_simulation(d / "semi.rrd", *semi, None, Windows((0.0, 1.0), (1.5, 2.0))),
                        SIM_TIMELINE),
        "3D floor": (record_simulation(d / "floor.rrd", *floor3d, None, Windows((0.0, 0.25), (0.3, 0.5))),
                     SIM_TIMELINE),
        "validate": (record_measurement(d / "val.rrd", t, acc, acc, x, z, rpm, references=refs), MEAS_TIMELINE),
        "simulation": (record_simulation(d / "sim.rrd", twin_model, run2, None, WINDOWS), SIM_TIMELINE),
        "optimisation": (record_optimization(d / "opt.rrd", history, run2, None, twin_model, WINDOWS, population),
                         GEN_TIMELINE),
        "nsga2": (record_optimization(d / "nsga2.rrd", history, run2, None, twin_model, WINDOWS, population, pareto,
                                      objective_names=("f1", "f2")), GEN_TIMELINE),
        "sweep": (record_optimization(d / "sweep.rrd", sweep, run2, None, twin_model, WINDOWS, population[:1],
                                      sweep=True), SWEEP_TIMELINE),
        "history only": (record_optimization(d / "hist.rrd", history), GEN_TIMELINE),
        "measurement": (record_measurement(d / "meas.rrd", t, acc, acc, x, z, rpm, truth=dict(t=t, x=x)),
                        MEAS_TIMELINE),
    }


KINDS = ["simulation", "semi-active", "3D floor", "optimisation", "nsga2", "sweep", "history only", "measurement",
         "validate"]


@pytest.mark.parametrize("kind", KINDS)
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


def test_best_design_tab_reads_on_the_generation_timeline(files, run2):
    """The viewer has one timeline per recording: the best design's tab holds static charts of the
    whole run (any timeline shows them) and its machine at rest on `generation`."""
    r = RecordingReader(files["optimisation"][0])
    assert BEST_TAB in r.view_names()
    best = [v for v in r.views() if v.origin.startswith("/best/")]
    assert [v.kind for v in best] == ["3D", "TextDocument", "2D", "2D", "2D", "2D"]
    assert {v.timeline for v in r.views()} == {GEN_TIMELINE}  # no tab asks for another timeline
    for v in best[2:]:
        shown = r.shown(v)
        assert not any(c.entity_path in shown and not c.is_static for c in r.chunks), v.name  # static only
        assert {f"{v.origin}/{p}" for p in ("x_labels", "y_labels", "x_title", "y_title")} <= shown
    strips = r.static("best/charts/displacement/x", "LineStrips2D:strips")[0]
    assert len(strips[0]) == len(run2.t)  # the whole run
    assert "pick `sim_time` in the time panel" in r.text()
    # On the generation timeline the tab's scene stands at rest (the run's first pose), not without its tub.
    g, rest = r.column("best/world/tub", "Transform3D:translation", GEN_TIMELINE)
    _, run = r.column("best/world/tub", "Transform3D:translation", SIM_TIMELINE)
    assert g.tolist() == [0] and rest[0][0].tolist() == run[0][0].tolist() and len(run) == 401
    assert len(r.column("best/world/suspension/spring1", "LineStrips3D:strips", GEN_TIMELINE)[1]) == 1


def test_sweep_opens_on_its_population(files):
    """A sweep has no generations: its designs lie on the `designs` timeline at their number, and
    neither its report nor its planes speak of a generation."""
    r = RecordingReader(files["sweep"][0])
    assert [v.kind for v in r.views()][:4] == ["2D", "2D", "2D", "TextDocument"]
    for v in r.views()[:3]:  # framed on the chart, its labels and colour bar, whatever the points
        (bounds,) = r.view_properties(v)["VisualBounds2D:range"]
        assert bounds["x_range"] == pytest.approx([-0.3, 2.02]) and bounds["y_range"] == pytest.approx([-0.2, 1.36])
    assert r.text().startswith("# Sweep: 6 designs") and "generation" not in r.text().replace("`generation`", "")
    n, members = r.column("design_space/k_c/members", "Points2D:positions", SWEEP_TIMELINE)
    assert n.tolist() == [6] and len(members[0]) == 6
    assert r.static("design_space/k_c/legend/swatch_0", "Points2D:labels")[0] == ["infeasible"]
    assert not any(GEN_TIMELINE in c.timeline_names for c in r.chunks)


def test_population_planes_have_axes_in_units_and_a_colour_legend(files):
    _, population, _ = _ga_inputs()
    r = RecordingReader(files["optimisation"][0])
    planes = [v for v in r.views() if v.origin.startswith("/design_space/")]
    assert [v.name for v in planes] == ["Population: c vs k", "Population: zs vs xs", "Population: zd vs xd"]
    for v in planes:
        assert {f"{v.origin}/{p}" for p in ("x_labels", "y_labels", "x_title", "y_title", "legend/bar",
                                           "legend/labels", "legend/swatch_0")} <= r.shown(v)
    assert r.static("design_space/xs_zs/x_title", "Points2D:labels")[0] == ["xs [mm]"]
    assert r.static("design_space/k_c/legend/swatch_0", "Points2D:labels")[0] == ["dead"]
    ticks = [float(t) for t in r.static("design_space/k_c/x_labels", "Points2D:labels")[0]]
    k = np.concatenate([d[:, 0] for d, _ in population])
    assert len(ticks) >= 3 and k.min() - 1e-9 <= min(ticks) and max(ticks) <= k.max() + 1e-9  # round k values in N/m


def test_members_at_one_point_are_drawn_once_and_larger(tmp_path):
    """A level grid puts many members on one point: one marker, its area the number of members."""
    genes = ("k", "c")
    history = [dict(generation=0, best_fitness=2.0, mean_fitness=1.0, total_fitness=5.0, dead=0, evaluations=5,
                    best_design=dict(k=5000.0, c=300.0))]
    designs = np.array([[5000.0, 300.0]] * 4 + [[6000.0, 400.0]])
    r = RecordingReader(record_optimization(tmp_path / "d.rrd", history, population=[(designs, np.arange(1.0, 6.0))],
                                            gene_names=genes))
    _, pos = r.column("design_space/k_c/members", "Points2D:positions", GEN_TIMELINE)
    _, radii = r.column("design_space/k_c/members", "Points2D:radii", GEN_TIMELINE)
    _, labels = r.column("design_space/k_c/members", "Points2D:labels", GEN_TIMELINE)
    assert len(pos[0]) == 2 and sorted(labels[0]) == ["1 member", "4 members"]
    assert max(radii[0]) == pytest.approx(2 * min(radii[0]))


@pytest.mark.parametrize("lo, hi, expected", [
    (0.0, 900.0, (-50.0, 1050.0)),  # rpm: the 100 rpm lines lie too close to label, 1000 is the next
    (-20.0, 920.0, (-70.0, 1050.0)),  # widened on the cheaper side (not down to -1000)
    (-8.0, 8.0, (-8.5, 10.5)),  # mm: one labelled line (0) unless the range reaches 10
    (60.0, 180.0, (55.0, 205.0)),
    (-230.0, 230.0, None),  # -200..200 labelled as it is
    (48.0, 83.0, None),
])
def test_time_series_ranges_that_the_viewer_labels(lo, hi, expected):
    assert charts.readable_range(lo, hi) == expected


def _view(r, title):
    """The one view whose name begins with `title` (its colour key follows)."""
    (v,) = [v for v in r.views() if v.name == title or v.name.startswith((title + ":", title + " ("))]
    return v


def test_drum_speed_and_displacement_charts_get_labelled_ranges(files):
    r = RecordingReader(files["simulation"][0])
    assert r.view_properties(_view(r, "Drum speed [rpm]"))["ScalarAxis:range"] == [[-50.0, 1050.0]]



def test_an_estimate_of_a_few_mm_gets_its_mm_scale(tmp_path):
    t = np.linspace(0.0, 4.0, 401)
    x = 0.008 * np.sin(2 * np.pi * 3 * t)  # +-8 mm: the viewer would label only 0
    acc = np.zeros((len(t), 3))
    m = RecordingReader(record_measurement(tmp_path / "m.rrd", t, acc, acc, x, 0.5 * x, np.full(len(t), 600.0)))
    assert m.view_properties(_view(m, "Displacement x [mm]"))["ScalarAxis:range"] == [[-8.5, 10.5]]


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
    assert {"Best k_r k_l [N/m]: k_r green, k_l orange", "Best fric (no unit)",
            "Best x_l x_r [mm]: x_l green, x_r orange"} <= r.view_names()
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


COLOUR_WORDS = ("red", "blue", "grey", "green", "orange", "purple", "teal", "black", "pink", "sky blue")


@pytest.mark.parametrize("kind", KINDS)
def test_no_legend_sits_over_the_data(files, kind):
    """Rerun draws a chart's legend box over its data (and cuts it off in short charts): every
    time-series view hides it, and a chart of several colours names them in its title."""
    r = RecordingReader(files[kind][0])
    charts_ = [v for v in r.views() if v.kind == "TimeSeries"]
    for v in charts_:
        assert r.view_properties(v).get("PlotLegend:visible") == [False], v.name
        colours = set()
        for e in r.shown(v):
            with contextlib.suppress(KeyError):
                colours |= {int(c) for row in r.static(e, "SeriesLines:colors") for c in row}
        if len(colours) > 1:
            assert sum(w in v.name for w in COLOUR_WORDS) >= 2, v.name


def _span(r, view) -> tuple[float, float] | None:
    (rng,) = r.view_properties(view).get("TimeAxis:view_range", [None])
    return None if rng is None else (rng["start"] * 1e-9, rng["end"] * 1e-9)


def test_the_semiactive_view_zooms_on_the_schedule(files, semi):
    """The dampers' own column: command, state, damping, drum speed and displacement over the span
    the schedule acts in (it switches at 40 and 250 rpm of the command, in the first 0.6 s of 2 s),
    beside the whole run's charts, which keep the whole run."""
    twin, traj = semi
    r = RecordingReader(files["semi-active"][0])
    t = traj.t[traj.control["damper1"]["u"] > 0]
    zoomed = [v for v in r.views() if _span(r, v) is not None]
    assert [v.name.split(",")[0] for v in zoomed] == ["Schedule", "Damping c(t) [N s/m]", "Dissipated power [W]",
                                                      "Drum speed [rpm]", "Tub displacement [mm]"]
    for v in zoomed:
        a, b = _span(r, v)
        assert a <= t[0] and t[-1] <= b and b - a <= 0.6 * traj.t[-1], v.name  # the schedule, zoomed
    assert _span(r, _view(r, "Tub displacement [mm]")) is None  # the whole run beside it
    speed = _view(r, "Drum speed [rpm], 0-1 s")
    assert "switched at 40 and 250 rpm" in speed.name  # the law's on_rpm and off_rpm, read off the run
    assert "/plots/schedule/on" in r.shown(speed)
    columns = [c for c in r._blueprint.values() if c.get("ContainerBlueprint:container_kind") == [3]]  # vertical
    assert max(len(c.get("ContainerBlueprint:contents", [])) for c in columns) <= 4  # no column of six charts


def test_the_cabinet_from_above_has_axes_a_scale_and_a_visible_trail(files, floor3d):
    """True to scale in mm with its axes; the feet's paths (micrometres on this run) magnified by a
    round gain the scale bar states, so that they show: each path is the foot's own, magnified."""
    twin, traj = floor3d
    r = RecordingReader(files["3D floor"][0])
    view = _view(r, "Cabinet from above [mm]")
    assert {f"/above/{p}" for p in ("x_labels", "y_labels", "x_title", "y_title", "rest", "path", "footprint",
                                    "scale", "scale_label")} <= r.shown(view)
    assert r.static("above/x_title", "Points2D:labels")[0] == ["x [mm]"]
    gain, bar_mm = (float(v) for v in re.fullmatch(r"Cabinet from above \[mm\]: feet's paths x(\d+), bar ([\d.e-]+) mm",
                                                    view.name).groups())
    assert r.static("above/scale_label", "Points2D:labels")[0] == [f"{bar_mm:g} mm"]
    assert gain >= 100 and str(int(gain)).strip("0") in ("1", "2", "5")
    (bounds,) = r.view_properties(view)["VisualBounds2D:range"]
    rest = np.array(r.static("above/rest", "LineStrips2D:strips")[0][0])
    paths = [np.array(p) for p in r.static("above/path", "LineStrips2D:strips")[0]]
    width, height = rest.max(axis=0) - rest.min(axis=0)
    lo, hi = np.min([p.min(axis=0) for p in paths], axis=0), np.max([p.max(axis=0) for p in paths], axis=0)
    assert bounds["x_range"][0] < lo[0] and hi[0] < bounds["x_range"][1]  # all of it in view
    reach = max(float(np.max(np.ptp(p, axis=0))) for p in paths)
    assert 0.03 * height < reach < 0.5 * height  # a trail that shows, within the footprint
    foot = 1e3 * traj.extra["foot_foot1_pos"][:, :2]
    scale = width / float(np.ptp(1e3 * np.stack([traj.extra[f"foot_foot{i}_pos"][0, 0] for i in range(1, 5)])))
    np.testing.assert_allclose(paths[0] - paths[0][0], gain * scale * (foot - foot[0]) * [1, -1], atol=1e-6)
    scale_bar = np.array(r.static("above/scale", "LineStrips2D:strips")[0][0])
    assert np.ptp(scale_bar[:, 0]) == pytest.approx(gain * bar_mm * scale)


def test_history_charts_label_their_generations(tmp_path):
    """Rerun labels a chart's generations only at powers of ten at least about 80 px apart: 9
    generations in a third of the window would show "#0" alone; their axis runs 0-10 instead, so
    that "#0" and "#10" show. Fewer generations (0-3) are labelled one by one as they are."""
    history, _, _ = _ga_inputs(n_gen=9, n_pop=2)
    r = RecordingReader(record_optimization(tmp_path / "h.rrd", history))
    for title in ("Fitness", "Total fitness", "Dead members red, evaluations (cumulative) grey", "Best k [N/m]"):
        (rng,) = r.view_properties(_view(r, title))["TimeAxis:view_range"]
        assert rng["start"] <= 0 and rng["end"] >= 10, title
    short = RecordingReader(record_optimization(tmp_path / "s.rrd", history[:4]))
    assert "TimeAxis:view_range" not in short.view_properties(_view(short, "Fitness"))


def test_validate_draws_each_trace_in_its_own_hue(files):
    """The estimate (red), the twin through the chain and the twin's exact motion: far apart colours."""
    r = RecordingReader(files["validate"][0])
    colours = {e: r.static(e, "SeriesLines:colors")[0][0] for e in
               ("displacement/x/estimate", "displacement/x/twin_through_the_chain", "displacement/x/twin_exact")}
    rgb = {e: np.array([(c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255], float) for e, c in colours.items()}
    pairs = [(a, b) for a in rgb for b in rgb if a < b]
    assert min(np.linalg.norm(rgb[a] - rgb[b]) for a, b in pairs) > 150
    assert _view(r, "Displacement x [mm]").name == \
        "Displacement x [mm]: estimate red, twin through the chain green, twin exact purple"
