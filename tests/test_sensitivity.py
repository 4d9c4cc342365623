"""One-at-a-time sensitivity: one batch, the 0 % row is the design itself, elasticities are the
central differences they claim to be, files are written, bad input is one line and exit 2."""

import csv

import pytest

from twin import SpinProfile, Windows, evaluate
from twin.studies import sensitivity as sens
from twin.cli import main
from twin.core.design import FIELDS, preset

PROFILE = SpinProfile(duration_s=4.0)  # short: the bookkeeping, not the physics, is under test
WINDOWS = Windows(transient=(0.0, 2.0), steady=(3.0, 4.0))
SHORT = ["--duration", "4", "--transient", "0:2", "--steady", "3:4"]


@pytest.fixture(scope="module")
def study(twin_model):
    return sens.sensitivity(twin_model, preset("paper-f3"), twin_model.machine, PROFILE, WINDOWS,
                            steps=(1, 10, 50), elasticity_step=0.01)


def test_zero_row_is_the_designs_own_metrics(twin_model, study):
    own = evaluate(twin_model, [preset("paper-f3")], twin_model.machine, PROFILE, WINDOWS)[0]
    zero = [r for r in study.rows if r.step_pct == 0]
    assert [r.variable for r in zero] == list(FIELDS)
    for r in zero:
        assert r.metrics.as_dict() == own.as_dict()  # bit for bit: same model, same batch layout
        assert all(study.change_pct(r, o) == 0 for o in sens.OUTPUTS)


def test_rows_change_one_variable_by_the_step(twin_model, study):
    d = preset("paper-f3")
    assert len(study.rows) == len(FIELDS) * 7
    for r in study.rows:
        assert r.value == pytest.approx(getattr(d, r.variable) * (1 + r.step_pct / 100), rel=1e-12)
    # Each row's metrics are those of its own design (checked against a separate evaluation).
    picks = [r for r in study.rows if r.step_pct in (-50, 50) and r.variable in ("c", "zd")]
    got = evaluate(twin_model, [d.replace(**{r.variable: r.value}) for r in picks], twin_model.machine,
                   PROFILE, WINDOWS)
    for r, g in zip(picks, got):
        assert r.metrics.as_dict() == g.as_dict()


def test_elasticities_are_central_differences_of_the_rows(study):
    # With a 1 % step in the table and a 1 % elasticity step the same designs are run twice.
    for v in FIELDS:
        rows = {r.step_pct: r for r in study.rows if r.variable == v}
        for o in sens.OUTPUTS:
            b = getattr(study.base, o)
            fd = (getattr(rows[1.0].metrics, o) - getattr(rows[-1.0].metrics, o)) / (0.02 * abs(b))
            assert study.elasticities[v][o] == pytest.approx(fd, rel=1e-12, abs=1e-12)


def test_the_whole_study_is_one_evaluation(twin_model, monkeypatch):
    calls = []
    real = sens.evaluate
    monkeypatch.setattr(sens, "evaluate", lambda twin, designs, *a, **k: calls.append(len(designs)) or
                        real(twin, designs, *a, **k))
    s = sens.sensitivity(twin_model, preset("paper"), profile=PROFILE, windows=WINDOWS, steps=(20,),
                         variables=("k", "c"))
    assert calls == [1 + 2 * 2 + 2 * 2] and s.simulations == 9


def test_cli_writes_csv_png_json(tmp_path, capsys):
    c, p, j = tmp_path / "s.csv", tmp_path / "s.png", tmp_path / "s.json"
    assert main(["sensitivity", *SHORT, "--steps", "10,50", "--variables", "k,zd", "--csv", str(c),
                 "--png", str(p), "--json", str(j)]) == 0
    out = capsys.readouterr().out
    assert "elasticities" in out and "% change of f3" in out
    rows = list(csv.DictReader(c.open()))
    assert len(rows) == 2 * 5 and rows[0]["variable"] == "k" and float(rows[0]["step_pct"]) == -50
    assert {"f1", "f2", "f3", "stepping_margin_N", "f3_change_pct", "stepping_ok"} <= set(rows[0])
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert j.stat().st_size > 0


@pytest.mark.parametrize("argv, text", [
    (["--steps", "5,abc"], "--steps must be comma-separated numbers (percent), got 'abc'"),
    (["--steps", "5,120"], "step 120 % must be > 0 and < 100"),
    (["--steps", "0"], "step 0 % must be > 0"),
    (["--steps", "nan"], "is not a finite number"),
    (["--variables", "k,spring"], "--variables takes some of"),
    (["--set", "k=-5"], "design k = -5 makes spring1.stiffness negative"),
    (["--design", "best"], "unknown design preset 'best'"),
    (["--png", "/nonexistent-dir/s.png"], "does not exist"),
])
def test_bad_input_is_one_line_exit_2(capsys, argv, text):
    assert main(["sensitivity", *argv]) == 2
    err = capsys.readouterr().err
    assert text in err and err.count("\n") == 1
