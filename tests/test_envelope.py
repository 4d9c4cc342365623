"""The safe spin-speed envelope: one batched grid, margins, the safe-speed definition, outputs."""

import json

import numpy as np
import pytest

from twin import SpinProfile, Windows, evaluate, load_model
from twin.core.design import PRESETS
from twin.studies.envelope import envelope, highest_safe, parse_grid, unsafe_below
from twin.core.errors import InputError

SHORT = SpinProfile(rpm=900, tau_s=0.6, duration_s=6.0)
WINDOWS = Windows(transient=(0.0, 3.0), steady=(4.0, 6.0))
SHORT_ARGS = ["--tau", "0.6", "--duration", "6", "--transient", "0:3", "--steady", "4:6"]


@pytest.fixture(scope="module")
def env():
    twin = load_model()
    return twin, envelope(twin, PRESETS["paper"], twin.machine, SHORT, (0.3, 0.7, 1.1, 1.5, 1.9), (600, 1000, 1400),
                          windows=WINDOWS)


def test_the_margin_falls_as_the_unbalance_grows_at_a_fixed_speed(env):
    _, e = env
    assert np.all(np.diff(e.margin_N, axis=0) < 0)  # down each column: heavier unbalance, less margin
    assert np.all(np.diff(e.excursion_mm, axis=0) > 0)
    assert e.margin_N[0, 0] > 0 > e.margin_N[-1, -1]


def test_grid_points_are_the_runs_one_by_one_and_the_safe_speed_follows_its_definition(env):
    twin, e = env
    i, j = 3, 1
    alone = evaluate(twin, [PRESETS["paper"]], twin.machine.replace(unbalance_mass_kg=1.5), SHORT.replace(rpm=1000),
                     WINDOWS)[0]
    assert e.metrics[i][j].as_dict() == alone.as_dict()
    for row, safe, top in zip(e.metrics, e.safe, e.max_safe_rpm):
        assert top == highest_safe(e.rpms, safe)
        for m, ok in zip(row, safe):
            assert ok == (m.status == "ok" and m.stepping_ok and m.radial_max_mm <= e.clearance_mm)
    assert highest_safe((400, 600, 800, 1000), (True, True, False, True)) == 1000  # its own run passes 800
    assert unsafe_below((400, 600, 800, 1000), (True, True, False, True)) == [800.0]
    assert highest_safe((400, 600), (False, False)) is None and unsafe_below((400, 600), (False, False)) == []
    assert e.clearance_mm == 25.0 and "estimate" in e.clearance_source


def test_envelope_cli_writes_table_json_png_and_a_recording_on_its_timeline(tmp_path, capsys):
    from twin.cli import main
    from twin.recording import RecordingReader

    j, png, rrd = tmp_path / "e.json", tmp_path / "e.png", tmp_path / "e.rrd"
    assert main(["envelope", "--masses", "0.4,1.6", "--rpms", "600:1000:400", "--clearance-mm", "22", "--quiet",
                 "--json", str(j), "--png", str(png), "--record", str(rrd), *SHORT_ARGS]) == 0
    out = capsys.readouterr().out
    assert "highest safe speed per unbalance" in out and "stepping margin (N)" in out
    r = json.loads(j.read_text())
    assert r["unbalance_kg"] == [0.4, 1.6] and r["rpm"] == [600.0, 1000.0] and len(r["grid"]) == 4
    assert r["clearance_mm"] == 22.0 and len(r["max_safe_rpm"]) == 2
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rec = RecordingReader(rrd)
    t, margin = rec.series("envelope/data/margin_N", "top_speed_rpm")
    assert list(t) == [600, 1000] and margin.shape == (2, 2)
    assert np.allclose(margin.T, [[g["stepping_margin_N"] for g in r["grid"][k:k + 2]] for k in (0, 2)])
    assert rec.unreadable_views() == []  # every view has data: static charts with axes
    assert [v.kind for v in rec.views()] == ["2D", "2D", "2D", "TextDocument"]
    for v in rec.views()[:3]:
        assert {f"{v.origin}/{p}" for p in ("x_labels", "y_labels", "x_title", "y_title", "legend/bar")} <= rec.entities
    assert rec.static("envelope/heatmap/x_labels", "Points2D:labels")[0] == ["600", "1000"]  # the grid's speeds
    assert rec.static("envelope/heatmap/y_labels", "Points2D:labels")[0] == ["0.4", "1.6"]  # and masses


@pytest.mark.parametrize("argv, text", [
    (["--masses", "0.4,-1"], "--masses must be one or more numbers > 0 kg"),
    (["--rpms", "1000,600"], "--rpms must increase strictly"),
    (["--rpm", "900"], "top speeds come from --rpms"),
    (["--clearance-mm", "0"], "clearance must be > 0 mm"),
    (["--set", "motor_torque_limit_Nm=-2"], "motor_torque_limit_Nm must be > 0"),
])
def test_bad_envelope_input_is_one_line_exit_2(capsys, argv, text):
    from twin.cli import main

    assert main(["envelope", "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert text in err and len(err.strip().splitlines()) == 1


def test_parse_grid():
    assert parse_grid("0.2:1.0:0.2", "m", "kg") == (0.2, 0.4, 0.6, 0.8, 1.0)
    with pytest.raises(InputError, match="STOP >= START"):
        parse_grid("1:0.5:0.1", "m", "kg")
