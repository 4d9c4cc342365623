"""twin sweep: plans (paper grid, TOML, LHS, CSV), streamed results, resume without duplicates or gaps."""

import itertools
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from twin.core import space as space_mod
from twin.studies import sweep as sw
from twin.evaluation.backend import Backend, DaskBackend, LocalBackend
from twin.cli import main
from twin.core.design import FIELDS, Design
from twin.core.errors import InputError
from twin.evaluation.local import evaluate
from twin.core.metrics import Windows
from twin.core.profiles import SpinProfile
from twin.sim.simulation import SimOptions

# A 3 s spin-up keeps the tests fast; the windows fit inside it.
PROFILE = SpinProfile(duration_s=3.0)
WINDOWS = Windows(transient=(0.0, 1.5), steady=(2.0, 3.0))
SHORT = ["--duration", "3", "--transient", "0:1.5", "--steady", "2:3", "--no-progress"]


class Interrupting(Backend):
    """Wraps a backend and raises KeyboardInterrupt (as Ctrl-C would) after `after` chunks."""

    def __init__(self, inner, after):
        self.inner, self.after = inner, after

    def chunk_size(self, n, options):
        return self.inner.chunk_size(n, options)

    def run_chunks(self, *args):
        for k, item in enumerate(self.inner.run_chunks(*args)):
            if k == self.after:
                raise KeyboardInterrupt
            yield item


def robustness_plan(base_machine, n=24, seed=3):
    """LHS over the paper's ranges and the unbalance angle, with one diverging design (NaN rows)."""
    plan = sw.lhs_plan(n, seed, space_mod.continuous(),
                       (sw.MachineAxis("unbalance_angle_rad", 0.0, 6.0),), base_machine)
    d = plan.designs.copy()
    d[5, 0] = 2e7  # far too stiff for RK4 at 5 ms: diverges
    return sw.Plan(plan.index, d, plan.machine_names, plan.machine_values, plan.base_machine, plan.label)


def run(twin, plan, out, **kw):
    return sw.run_sweep(twin, plan, out, profile=PROFILE, windows=WINDOWS, **kw)


# -- plans -------------------------------------------------------------------------------------------------
def test_paper_grid_is_every_level_combination_in_product_order():
    plan = sw.paper_grid()
    assert len(plan) == 8 ** 6 == 262144 and plan.machine_names == ()
    rows = list(space_mod.paper().grid())
    assert np.array_equal(plan.designs, np.array(rows))  # same levels and order as twin optimize's space
    assert np.array_equal(plan.index, np.arange(262144))
    levels = space_mod.PAPER_LEVELS
    assert all(set(plan.designs[:, j]) == set(levels[f]) for j, f in enumerate(FIELDS))


def test_lhs_plan_is_the_space_lhs_and_stratified():
    space = space_mod.continuous()
    plan = sw.lhs_plan(40, 7, space)
    assert np.array_equal(plan.designs, space.lhs(40, 7))  # with no machine axes: exactly the space's LHS
    axis = sw.MachineAxis("unbalance_mass_kg", 0.5, 1.0)
    plan = sw.lhs_plan(40, 7, space, (axis,))
    u = np.column_stack([(plan.designs[:, j] - g.low) / (g.high - g.low) for j, g in enumerate(space.genes)]
                        + [(plan.machine_values[:, 0] - 0.5) / 0.5])
    # Latin hypercube: each of the 40 equal bins of every variable holds exactly one sample.
    assert all(sorted(np.floor(u[:, j] * 40).astype(int)) == list(range(40)) for j in range(7))
    assert not np.array_equal(plan.designs, sw.lhs_plan(40, 8, space).designs)


def test_sweep_file_grid_over_designs_and_machine(tmp_path, twin_model):
    f = tmp_path / "space.toml"
    f.write_text("[k]\nlevels = [5000, 7000]\n[c]\nlow = 150\nhigh = 400\nn = 2\n"
                 "[beta0]\nlevels = [0.0, 1.5, 3.0]\n")
    space, axes = sw.load_sweep_space(f, twin_model.design)
    plan = sw.grid_plan(space, axes, twin_model.machine)
    assert plan.machine_names == ("unbalance_angle_rad",) and len(plan) == 12
    expect = [(k, c, a) for k, c, a in itertools.product([5000, 7000], [150, 400], [0.0, 1.5, 3.0])]
    got = [(r[0], r[1], m) for r, m in zip(plan.designs, plan.machine_values[:, 0])]
    assert got == expect
    assert np.all(plan.designs[:, 2:] == np.array(twin_model.design.as_tuple()[2:]))  # unswept genes: base
    res = run(twin_model, plan, None)
    machines = [twin_model.machine.replace(unbalance_angle_rad=a) for *_, a in expect]
    ref = evaluate(twin_model, plan.design_list(slice(None)), machines, PROFILE, WINDOWS)
    assert np.array_equal(res.columns["f3"], [m.f3 for m in ref])
    assert len(set(res.columns["f1"][:3])) == 3  # the unbalance angle changes the transient


@pytest.mark.parametrize("text, msg", [
    ("[k\nlevels = [1, 2]", "does not parse as TOML"),
    ("[kk]\nlevels = [1, 2]", "unknown variable 'kk'"),
    ("[k]\nlevels = [2, 1]", "increasing"),
    ("[k]\nlow = 5\n", "needs levels"),
    ("[k]\nlow = 7000\nhigh = 5000\n", "low < high"),
    ("[c]\nlow = 150\nhigh = 400\n", "a grid needs levels"),
    ("[k]\nlevels = [-5, 5]\n", "row 0: k = -5 makes spring1.stiffness negative"),
    ("", "declares no variable"),
])
def test_bad_sweep_files_are_one_line_errors(tmp_path, twin_model, text, msg):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(InputError, match=msg) as e:
        sw.check_plan(twin_model, sw.grid_plan(*sw.load_sweep_space(f, twin_model.design), twin_model.machine))
    assert "\n" not in str(e.value)


def test_designs_csv_reads_machine_columns_and_names_bad_rows(tmp_path, twin_model):
    good = tmp_path / "d.csv"
    good.write_text("k,c,xs,zs,xd,zd,mu\n6155,308.6,0.075,0.19,0.075,0.205,0.5\n\n7000,200,0.05,0.2,0.05,0.15,0.9\n")
    plan = sw.read_designs_csv(good, twin_model.machine, twin_model)
    assert plan.machine_names == ("unbalance_mass_kg",) and list(plan.machine_values[:, 0]) == [0.5, 0.9]
    assert plan.design_list([0])[0] == Design.of(FIELDS, (6155, 308.6, 0.075, 0.19, 0.075, 0.205))
    cases = [("k,c,xs,zs,xd\n1,2,3,4,5\n", "missing column\\(s\\) zd"),
             ("k,c,xs,zs,xd,zd,f9\n1,2,3,4,5,6,7\n", "unknown column\\(s\\) f9"),
             ("k,c,xs,zs,xd,zd\n6155,308.6,0.075,0.19,0.075,0.205\n6155,abc,0.075,0.19,0.075,0.205\n",
              "row 1 \\(line 3\\): c must be a number, got 'abc'"),
             ("k,c,xs,zs,xd,zd\n-1,308.6,0.075,0.19,0.075,0.205\n", "row 0 \\(line 2\\): design k = -1 makes"),
             ("k,c,xs,zs,xd,zd\n6155,nan,0.075,0.19,0.075,0.205\n", "row 0 \\(line 2\\): c must be finite"),
             ("k,c,xs,zs,xd,zd\n6155,308.6,0.075\n", "row 0 \\(line 2\\): 3 values for 6 columns"),
             ("k,c,xs,zs,xd,zd\n", "no design rows")]
    for text, msg in cases:
        good.write_text(text)
        with pytest.raises(InputError, match=msg):
            sw.read_designs_csv(good, twin_model.machine, twin_model)


def test_cli_bad_input_exit_2_one_line(tmp_path, capsys):
    bad_csv = tmp_path / "d.csv"
    bad_csv.write_text("k,c,xs,zs,xd,zd\n6155,308.6,0.075,0.19,0.075,oops\n")
    bad_toml = tmp_path / "g.toml"
    bad_toml.write_text("[k]\nlevels = [1, 2")
    out = tmp_path / "r.csv"
    for argv, msg in ((["--designs", str(bad_csv)], "row 0 (line 2): zd must be a number"),
                      (["--grid", str(bad_toml)], "does not parse as TOML"),
                      (["--lhs", "5", "--grid", "paper"], "--lhs samples the model's ranges itself"),
                      (["--grid", "paper", "--seed", "3"], "--seed only applies to --lhs"),
                      (["--lhs", "0"], "N >= 1"),
                      ([], "give the designs")):
        assert main(["sweep", *argv, "--out", str(out), *SHORT]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert msg in err[-1] and err[-1].startswith("twin sweep: error:") and len(err) == 1
    assert not out.exists()  # nothing written for bad input


# -- streaming, resume ---------------------------------------------------------------------------------------
def test_interrupted_sweep_resumes_with_exactly_one_row_per_design(tmp_path, twin_model):
    plan = robustness_plan(twin_model.machine)
    full = tmp_path / "full.csv"
    run(twin_model, plan, full, options=SimOptions(chunk=5))
    part = tmp_path / "part.csv"
    with pytest.raises(sw.SweepInterrupted) as e:
        run(twin_model, plan, part, backend=Interrupting(LocalBackend(), after=2), options=SimOptions(chunk=5))
    assert (e.value.done, e.value.total) == (10, 24)
    assert list(sw.read_results(part)["index"]) == list(range(10))  # finished chunks are on disk
    with part.open("a") as fh:  # a kill in the middle of a write leaves half a line
        fh.write("10,6000.0,2")
    res = run(twin_model, plan, part, options=SimOptions(chunk=7))
    assert (res.resumed, res.evaluated) == (10, 14)
    assert part.read_bytes() == full.read_bytes()  # one row per design, same bits, index order
    assert (res.columns["status"] == "diverged").sum() == 1
    again = run(twin_model, plan, part)  # a finished sweep: nothing left to do
    assert again.evaluated == 0 and part.read_bytes() == full.read_bytes()


def test_killed_cli_sweep_resumes(tmp_path, twin_model):
    out = tmp_path / "k.csv"
    argv = ["sweep", "--lhs", "160", "--seed", "1", "--chunk", "2", "--threads", "1", "--out", str(out), *SHORT,
            "--machine", "model"]
    proc = subprocess.Popen([sys.executable, "-m", "twin", *argv], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        if out.exists() and out.read_bytes().count(b"\n") >= 3:  # header + 2 rows at least
            break
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL  # it was killed mid-sweep, not finished
    before = len(sw.read_results(out)["index"]) if out.read_bytes().endswith(b"\n") else None
    assert main(argv) == 0
    rows = sw.read_results(out)
    assert list(rows["index"]) == list(range(160))
    ref = run(twin_model, sw.lhs_plan(160, 1, space_mod.continuous(), (), twin_model.machine), None)
    assert np.array_equal(rows["f2"], ref.columns["f2"])
    assert before is None or before < 160


def test_dask_sweep_gives_the_local_rows_and_resumes_across_backends(tmp_path, twin_model):
    plan = robustness_plan(twin_model.machine, n=40)
    local = tmp_path / "local.csv"
    run(twin_model, plan, local)
    with DaskBackend(workers=2, chunk=4) as dask:
        remote = tmp_path / "dask.csv"
        res = run(twin_model, plan, remote, backend=dask)
        assert res.evaluated == 40
        assert remote.read_bytes() == local.read_bytes()  # chunks finished out of order, file sorted
        mixed = tmp_path / "mixed.csv"
        with pytest.raises(sw.SweepInterrupted):
            run(twin_model, plan, mixed, backend=Interrupting(dask, after=3))
    res = run(twin_model, plan, mixed)  # the rest locally
    assert res.resumed == 12 and mixed.read_bytes() == local.read_bytes()


def test_parquet_output_streams_then_converts(tmp_path, twin_model):
    plan = robustness_plan(twin_model.machine, n=12)
    csv_out, pq_out = tmp_path / "r.csv", tmp_path / "r.parquet"
    run(twin_model, plan, csv_out)
    with pytest.raises(sw.SweepInterrupted):
        run(twin_model, plan, pq_out, backend=Interrupting(LocalBackend(), after=1), options=SimOptions(chunk=4))
    journal = sw.SweepFiles.for_output(pq_out).journal
    assert journal.exists() and not pq_out.exists()
    run(twin_model, plan, pq_out, options=SimOptions(chunk=4))
    assert pq_out.exists() and not journal.exists()
    a, b = sw.read_results(csv_out), sw.read_results(pq_out)
    assert list(a) == list(b)
    for c in a:
        assert np.array_equal(a[c], b[c], equal_nan=c not in ("status", "stepping_ok", "index")), c


def test_resume_refuses_other_settings_and_foreign_files(tmp_path, twin_model):
    plan = sw.lhs_plan(6, 0, space_mod.continuous(), (), twin_model.machine)
    out = tmp_path / "r.csv"
    run(twin_model, plan, out)
    with pytest.raises(InputError, match="different profile"):
        sw.run_sweep(twin_model, plan, out, profile=PROFILE.replace(rpm=800.0), windows=WINDOWS)
    with pytest.raises(InputError, match="different plan"):
        run(twin_model, sw.lhs_plan(6, 1, space_mod.continuous(), (), twin_model.machine), out)
    res = sw.run_sweep(twin_model, plan, out, profile=PROFILE.replace(rpm=800.0), windows=WINDOWS, overwrite=True)
    assert res.evaluated == 6
    foreign = tmp_path / "mine.csv"
    foreign.write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="not started by twin sweep"):
        run(twin_model, plan, foreign)
    assert foreign.read_text() == "a,b\n1,2\n"


def test_top_ranks_feasible_rows_only():
    cols = {"status": np.array(["ok", "ok", "diverged", "ok", "ok"], dtype=object),
            "stepping_ok": np.array([True, False, False, True, True]),
            "f1": np.array([3.0, 9.0, np.nan, 5.0, 3.0])}
    assert list(sw.top(cols, "f1", 10)) == [3, 0, 4]  # infeasible 9.0 is out; tie keeps index order
    assert list(sw.top(cols, "f1", 1)) == [3]
    with pytest.raises(InputError, match="unknown fitness"):
        sw.top(cols, "f4", 1)


def test_cli_sweep_designs_csv_top(tmp_path, capsys):
    d = tmp_path / "d.csv"
    d.write_text("k,c,xs,zs,xd,zd\n" + "\n".join(",".join(repr(v) for v in p.as_tuple()) for p in (
        Design.of(FIELDS, (6155, 308.6, 0.075, 0.19, 0.075, 0.205)), Design.of(FIELDS, (5000, 364.29, 0.0729, 0.1717, 0.0871, 0.1459)),
        Design.of(FIELDS, (7142.9, 150, 0.0729, 0.2126, 0.0871, 0.1)))) + "\n")
    out = tmp_path / "r.csv"
    assert main(["sweep", "--designs", str(d), "--out", str(out), "--top", "2", "--fitness", "f2", *SHORT]) == 0
    text = capsys.readouterr().out
    assert "3 designs: 3 ok" in text and "best 2 feasible by f2" in text
    rows = sw.read_results(out)
    assert list(rows) == ["index", *FIELDS, *sw.RESULT_KEYS]
    best = sw.top(rows, "f2", 2)
    table = text.split("best 2 feasible by f2:")[1].strip().splitlines()
    assert [int(line.split()[1]) for line in table[1:]] == [int(rows["index"][i]) for i in best]


def test_paper_grid_script_on_a_tiny_subset(tmp_path, capsys):
    """scripts/paper_grid.py end to end on a few grid rows (the full grid is the lead's call)."""
    import importlib.util
    import json
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("paper_grid", Path(__file__).parent.parent / "scripts" / "paper_grid.py")
    pg = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pg)
    # The Table 5 designs sit on the grid (to their printed digits): level -> row round trip.
    plan = sw.paper_grid()
    rows = pg.subset_rows(12)
    assert np.array_equal(pg.grid_index(pg.level_indices(plan.designs[rows])), rows)
    out = tmp_path / "grid.csv"
    ga = tmp_path / "ga.json"
    ga.write_text(json.dumps({"settings": {"fitness": "f2"}, "evaluations": 120,
                              "best": {"design": plan.design_list([27118])[0].as_dict(), "fitness": 55.0},
                              "history": [{"evaluations": 50, "best_fitness": 50.0},
                                          {"evaluations": 90, "best_fitness": 55.0}]}))
    argv = ["--subset", "12", "--out", str(out), "--ga", str(ga), *SHORT]
    assert pg.main(argv) == 0
    text = capsys.readouterr().out
    res = sw.read_results(out)
    assert len(res["index"]) == len(rows) and list(res["index"]) == list(rows)
    for fit in ("f1", "f2", "f3"):
        best = int(res["index"][sw.top(res, fit, 1)[0]])
        assert f"| {fit} | grid optimum (row {best}) |" in text
        assert f"| {fit} | Table 5 grid point (row " in text
    assert "| f2 | GA paper mode (120 evaluations, best first at 90) |" in text  # no mode: written before the GA had modes
    assert (tmp_path / "grid.md").read_text().strip() == text.strip()
    assert pg.main(argv) == 0  # resumed: everything is on disk already
    assert sw.read_results(out)["index"].tolist() == list(rows)


def test_sweep_of_a_3d_model_writes_its_extra_measures(tmp_path):
    from twin import load_model

    twin3 = load_model("washer3d")
    extra = sw.extra_metric_keys(twin3)
    assert "rock_x_max_deg" in extra and sw.extra_metric_keys(load_model()) == ()
    plan = sw.lhs_plan(4, 0, space_mod.continuous(), (), twin3.machine)
    res = run(twin3, plan, tmp_path / "r3.csv")
    rows = sw.read_results(tmp_path / "r3.csv")
    assert list(rows) == list(sw.result_columns(plan, extra))
    ref = evaluate(twin3, plan.design_list(slice(None)), twin3.machine, PROFILE, WINDOWS)
    for k in extra:
        assert np.array_equal(rows[k], [m.extra[k] for m in ref]) and np.array_equal(res.columns[k], rows[k])


# -- profile genes and load sets, through any evaluator ---------------------------------------------------
def test_a_sweep_sweeps_profile_genes(twin_model):
    """Design columns ending in profile.* shape each row's drive; a drive still ramping over the steady
    window is dead (profile_not_steady), the others are the rows evaluate gives for those drives."""
    from twin.core import profile_space
    from twin.evaluation.genes import NOT_STEADY, unsteady

    base = twin_model.design
    space = space_mod.DesignSpace((space_mod.Gene("k", 4000.0, 6000.0, (4000.0, 6000.0)),), base, "two")
    taus = (0.3, 3.0)
    assert unsteady(PROFILE.replace(tau_s=taus[0]), WINDOWS) is None
    assert unsteady(PROFILE.replace(tau_s=taus[1]), WINDOWS) is not None
    space = profile_space.extend(space, (space_mod.Gene("profile.tau_s", taus[0], taus[1], taus),), PROFILE)
    plan = sw.grid_plan(space, base_machine=twin_model.machine)
    assert plan.design_names[-1] == "profile.tau_s" and len(plan) == 4
    res = run(twin_model, plan, None)
    for i, row in enumerate(plan.designs):
        k, tau = row[plan.design_names.index("k")], row[-1]
        if tau == taus[1]:
            assert res.columns["status"][i] == NOT_STEADY and np.isnan(res.columns["f3"][i])
            continue
        want = evaluate(twin_model, [base.replace(k=k)], twin_model.machine, PROFILE.replace(tau_s=tau), WINDOWS)[0]
        assert res.columns["status"][i] == "ok" and res.columns["f3"][i] == want.f3
        assert res.columns["x_tr_max_mm"][i] == want.x_tr_max_mm


def test_a_sweep_runs_a_load_set_through_any_evaluator(twin_model):
    """A load-set sweep's rows are evaluate_loads' results, here and through a wrapped evaluator."""
    from twin.evaluation import loads as loads_mod

    ls = loads_mod.from_dict({"case": [{"name": "nominal"}, {"name": "heavy", "unbalance_mass_kg": 1.0}]})
    designs = [twin_model.design.replace(k=k) for k in (4000.0, 5000.0, 6000.0)]
    plan = sw.Plan(np.arange(3), np.array([d.as_tuple() for d in designs]), base_machine=twin_model.machine,
                   design_names=twin_model.variable_names)
    fast = PROFILE.replace(tau_s=0.3)  # steady over the steady window, as a load set needs
    want = loads_mod.evaluate_loads(twin_model, plan.design_list(slice(None)), ls, twin_model.machine, fast, WINDOWS)
    for backend in (None, Interrupting(LocalBackend(), after=99)):
        res = sw.run_sweep(twin_model, plan, None, profile=fast, windows=WINDOWS, loads=ls, backend=backend)
        assert list(res.columns["f3"]) == [r.f3 for r in want]
        assert list(res.columns["f3@heavy"]) == [r.case("heavy").f3 for r in want]
        assert list(res.columns["stepping_ok"]) == [r.stepping_ok for r in want]
