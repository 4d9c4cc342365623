"""Results say what they are: a run with no valid measures is not ok (exit 3), a sweep's yes/no
measures survive a rewrite of its file, a dead load case shows what was measured, and a steady window
the user gives is measured where given by every command."""

import json
import math

import numpy as np
import pytest

from twin import load_model
from twin.cli import main
from twin.core.metrics import NO_MOTION, Metrics, Windows
from twin.core.profiles import SpinProfile
from twin.evaluation.backend import Backend
from twin.studies import sweep as sw

SHORT = ["--duration", "3", "--transient", "0:1.5", "--steady", "2:3"]


# -- a run without measures ------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["--rpm", "0"], ["--set", "r=1e-9"]], ids=["still-drum", "no-unbalance"])
def test_a_run_whose_tub_does_not_move_is_no_motion_exit_3_with_null_metrics(argv, tmp_path, capsys):
    j = tmp_path / "r.json"
    assert main(["simulate", *argv, *SHORT, "--json", str(j)]) == 3
    r = json.loads(j.read_text())
    assert r["status"] == NO_MOTION and "did not move measurably" in r["message"]
    assert all(v is None for k, v in r["metrics"].items() if k != "stepping_ok")
    assert f"status  {NO_MOTION} (the tub did not move" in capsys.readouterr().out


def test_a_sweep_counts_no_motion_rows_as_neither_ok_nor_feasible_and_does_not_rank_them(tmp_path, capsys):
    d = tmp_path / "d.csv"
    d.write_text("k,c,xs,zs,xd,zd,r\n" + "".join(f"6155,308.6,0.075,0.19,0.075,0.205,{r}\n"
                                                    for r in (0.25, 1e-9, 0.2)))
    assert main(["sweep", "--designs", str(d), "--top", "3", "--no-progress", *SHORT]) == 0
    out = capsys.readouterr().out
    assert "3 designs: 2 ok, 1 no_motion, 2 feasible" in out
    table = out.split("best 2 feasible by f3:")[1].strip().splitlines()[1:]
    assert sorted(int(line.split()[1]) for line in table) == [0, 2]  # row 1 has no f3 to rank


# -- a sweep file rewritten in index order keeps its yes/no measures ----------------------------------------------
class Backwards(Backend):
    """Chunks come back last first (as Dask may finish them), with the measures of a cabinet on feet."""

    name = "backwards"

    def __init__(self, extra_keys):
        self.extra_keys = extra_keys

    def chunk_size(self, n, options):
        return 1

    def run_chunks(self, twin, chunks, windows, options):
        chunks = list(chunks)
        for n in reversed(range(len(chunks))):
            if n == 1:  # a run without measures: none of the extras
                yield n, [Metrics.failed("diverged")]
                continue
            extra = {k: (n % 2 == 0) if k in ("walked", "lifted", "turned", "criterion_agrees") else 0.1 * n + 0.5
                     for k in self.extra_keys}
            yield n, [Metrics(*[1.0 + n] * 12, stepping_ok=True, stepping_margin_N=3.0, extra=extra)]


def test_a_sweep_rewritten_in_index_order_keeps_the_yes_no_measures_as_written(tmp_path):
    floor = load_model("washer2d_floor")
    extra = sw.extra_metric_keys(floor)
    assert {"walked", "lifted", "turned", "criterion_agrees"} <= set(extra)
    plan = sw.Plan(np.arange(3), np.array([floor.design.as_tuple()] * 3), base_machine=floor.machine,
                   design_names=floor.variable_names)
    out = tmp_path / "r.csv"
    profile, windows = SpinProfile(duration_s=3.0), Windows((0.0, 1.5), (2.0, 3.0))
    sw.run_sweep(floor, plan, out, backend=Backwards(extra), profile=profile, windows=windows)
    lines = out.read_text().splitlines()
    head = lines[0].split(",")
    rows = [dict(zip(head, line.split(","))) for line in lines[1:]]
    assert [r["index"] for r in rows] == ["0", "1", "2"]  # sorted: the chunks came back 2, 1, 0
    for k in ("walked", "lifted", "turned", "criterion_agrees", "stepping_ok"):
        assert [r[k] for r in rows] == ["1", "nan" if k != "stepping_ok" else "0", "1"], k
    back = sw.read_results(out)
    assert list(back["walked"][[0, 2]]) == [1.0, 1.0] and math.isnan(back["walked"][1])


# -- a load set's dead case ----------------------------------------------------------------------------------------
def test_a_dead_load_case_shows_its_measured_fitness_marked_dead():
    from types import SimpleNamespace

    from twin.cli._robust import summary_lines
    from twin.evaluation.loads import LoadResult

    alive = Metrics(*[10.0] * 11, 57.6308, stepping_ok=True, stepping_margin_N=3.6, spin_up_s=5.4)
    dead = Metrics(*[10.0] * 11, 41.25, stepping_ok=False, stepping_margin_N=-2.0, spin_up_s=5.4)
    m = LoadResult(("nominal", "heavy"), (1.0, 1.0), (alive, dead))
    result = SimpleNamespace(best_metrics=m, settings=SimpleNamespace(fitness="f3"), limiting_case=m.worst_case)
    lines = summary_lines(result)
    heavy = next(line for line in lines if "heavy" in line and "f3" in line)
    assert "f3   41.2500" in heavy and "DEAD (scores 0)" in heavy and "0.0000" not in heavy
    assert "DEAD" not in next(line for line in lines if "nominal" in line)


# -- a given steady window ----------------------------------------------------------------------------------------
GIVEN = ["--duration", "4", "--transient", "0:2", "--steady", "3:4"]  # the ramp still climbs over 3-4 s


@pytest.mark.parametrize("argv", [["simulate", "--loads", "loads"],
                                  ["envelope", "--masses", "0.5", "--rpms", "600", "--quiet"]],
                         ids=["loads", "envelope"])
def test_a_given_steady_window_is_measured_where_given_a_default_one_must_be_steady(argv, capsys):
    assert main([*argv, *GIVEN]) == 0, capsys.readouterr().err
    capsys.readouterr()
    assert main([*argv, "--duration", "4", "--transient", "0:2"]) == 2  # the default window, 2:4 s, is not steady
    assert "does not lie at a steady spin speed" in capsys.readouterr().err
