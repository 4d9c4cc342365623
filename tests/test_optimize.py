"""The GA (default and paper mode): dead members, two-stage termination, determinism, cache, checkpoint/resume."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from twin.core import space as space_mod
from twin.cli import main
from twin.core.design import PRESETS
from twin.core.errors import InputError
from twin.evaluation.local import evaluate
from twin.core.machine import Machine
from twin.core.metrics import Metrics
from twin.studies.optimize import GASettings, Interrupted, load_checkpoint, optimize, pareto_mask

SPACE = space_mod.paper()


def fake(fitness: float, ok: bool = True) -> Metrics:
    return Metrics(x_tr_max_mm=1, x_tr_min_mm=-1, z_tr_max_mm=1, z_tr_min_mm=-1, x_ss_amp_mm=1, z_ss_amp_mm=1,
                   radial_max_mm=1, span_st_m=1 / fitness, span_tr_m=1, f1=fitness, f2=fitness, f3=fitness,
                   stepping_ok=ok, stepping_margin_N=1.0 if ok else -1.0)


class Counting:
    """Synthetic evaluator: fitness is a smooth function of the design; counts what it simulates."""

    def __init__(self, fn, dead=lambda d: False):
        self.fn, self.dead, self.seen = fn, dead, []

    def __call__(self, designs):
        self.seen.extend(d.as_tuple() for d in designs)
        return [fake(self.fn(d), ok=not self.dead(d)) for d in designs]


def smooth(d):
    return 100.0 + d.k / 1000.0 - 50 * abs(d.zd - 0.15)


def run(evaluator, **kw):
    settings = GASettings(**({"population": 10, "generations": 8, "seed": 3, "mode": "paper"} | kw))
    return optimize(None, SPACE, settings, machine=Machine(), evaluator=evaluator)


def test_stage_one_stops_after_five_flat_generations_and_takes_the_last_generations_best():
    result = run(Counting(lambda d: 100.0), stall_tolerance=0.01, generations=50)
    assert result.termination["stage"] == 1 and result.termination["generation"] == 5
    assert len(result.history) == 6  # generations 0..5
    last = result.populations[-1]
    assert result.best_design == SPACE.design(last[0][int(np.argmax(last[1]))])


def test_stage_two_runs_to_the_cap_and_takes_the_best_of_all_generations():
    result = run(Counting(smooth), stall_tolerance=0.0, generations=8)
    assert result.termination["stage"] == 2 and result.termination["generation"] == 8
    best_ever = max(g.best_fitness for g in result.history)
    assert result.best_fitness == best_ever == smooth(result.best_design)


def test_total_fitness_rule_uses_the_relative_change():
    # Fitness that halves every call: totals change by 50 % per generation, so stage 1 never fires.
    calls = {"n": 0}

    def shrinking(d):
        calls["n"] += 1
        return 1e6 / calls["n"]

    result = run(Counting(shrinking), stall_tolerance=0.01, generations=7)
    assert result.termination["stage"] == 2


@pytest.mark.parametrize("mode", [{"mode": "paper", "stall_tolerance": 0.0}, {"mode": "default"}])
def test_dead_members_score_zero_and_have_no_offspring(mode):
    dead = lambda d: d.k > 6000  # noqa: E731
    result = run(Counting(smooth, dead=dead), generations=6, **mode)
    for designs, fit in result.populations:
        for row, f in zip(designs, fit):
            assert (f == 0.0) == dead(SPACE.design(row))
    assert all(g.dead == int(sum(dead(SPACE.design(r)) for r in p[0])) for g, p in
               zip(result.history, result.populations))
    assert not dead(result.best_design)


def test_a_stepping_design_is_dead_in_the_real_twin(twin_model):
    light = Machine(machine_mass_kg=41.0, friction=0.05)  # a light machine on a slippery floor walks
    m = evaluate(twin_model, [PRESETS["paper"]], light)[0]
    assert not m.stepping_ok and m.stepping_margin_N < 0 and m.fitness("f3") == 0.0


@pytest.mark.parametrize("mode", [{"mode": "paper", "stall_tolerance": 0.0}, {"mode": "default", "patience": 0},
                                  {"method": "de", "mode": "default", "patience": 0}])
def test_same_seed_same_run_and_designs_are_simulated_once(mode):
    a_eval, b_eval = Counting(smooth), Counting(smooth)
    a = run(a_eval, **mode)
    b = run(b_eval, **mode)
    assert [g.as_dict() for g in a.history] == [g.as_dict() for g in b.history]
    assert len(a_eval.seen) == len(set(a_eval.seen)) == a.evaluations  # cache: nothing simulated twice
    assert a.evaluations < 10 * 9  # repeats across generations were not re-simulated
    c = run(Counting(smooth), seed=4, **mode)
    assert [g.best_design for g in c.history] != [g.best_design for g in a.history]


@pytest.mark.parametrize("mode", [{"mode": "paper", "stall_tolerance": 0.0}, {"mode": "default", "patience": 0},
                                  {"method": "de", "mode": "default", "patience": 0}])
def test_checkpoint_resume_equals_an_uninterrupted_run(tmp_path, mode):
    full_eval = Counting(smooth)
    full = run(full_eval, generations=8, **mode)
    ckpt = tmp_path / "ga.ckpt"

    def stop_at_2(g):
        if g.generation == 2:
            raise KeyboardInterrupt

    first = Counting(smooth)
    with pytest.raises(Interrupted) as e:
        optimize(None, SPACE, GASettings(**({"population": 10, "generations": 8, "seed": 3} | mode)),
                 machine=Machine(), evaluator=first, checkpoint=ckpt, progress=stop_at_2)
    assert e.value.result.history[-1].generation == 2
    saved = {t for t, _ in load_checkpoint(ckpt).cache}
    again = Counting(smooth)
    resumed = optimize(None, None, resume=ckpt, evaluator=again)
    assert [g.as_dict() for g in resumed.history] == [g.as_dict() for g in full.history]
    assert resumed.best_design == full.best_design and resumed.termination == full.termination
    assert resumed.polish == full.polish and (bool(full.polish) == (mode == {"mode": "default", "patience": 0}))
    # only what the checkpoint lacked is simulated (a DE resume replays the run from the cache)
    assert sorted(again.seen) == sorted(set(full_eval.seen) - saved)


def _checkpoint(tmp_path, **kw):
    ckpt = tmp_path / "ga.json"
    optimize(None, SPACE, GASettings(**({"population": 6, "generations": 3, "seed": 1} | kw)), machine=Machine(),
             evaluator=Counting(smooth), checkpoint=ckpt)
    return ckpt


def test_a_pickled_checkpoint_is_refused_unread_and_runs_nothing(tmp_path, capsys):
    """A checkpoint is data: a pickle whose loading would run a command (here, in this process) is
    refused by name, exit 2, and the command never runs."""
    import os
    import pickle

    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    bad = tmp_path / "ga.ckpt"
    bad.write_bytes(pickle.dumps({"version": 2, "state": Payload()}))
    assert main(["optimize", "--resume", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a twin optimize checkpoint" in err[0] and "pickles" in err[0]
    assert not marker.exists()


@pytest.mark.parametrize("edit, text", [
    (lambda d: d.pop("settings"), "missing field 'settings'"),
    (lambda d: d.update(extra=1), "unknown field 'extra'"),
    (lambda d: d["settings"].update(population="6"), "settings.population: expected an integer"),
    (lambda d: d["settings"].update(population=1), "`population` must be >= 2"),
    (lambda d: d["cache"]["results"][0]["metrics"].update(code="x"), "cache.results[0]: unknown field 'code'"),
    (lambda d: d["cache"]["designs"].append(d["cache"]["designs"][0]), "one result per design"),
    (lambda d: d.update(version=2), "is of version 2"),
    (lambda d: d.update(format="pickle"), "is not a twin optimize checkpoint"),
])
def test_a_malformed_checkpoint_is_refused_by_name(tmp_path, edit, text):
    ckpt = _checkpoint(tmp_path)
    doc = json.loads(ckpt.read_text())
    edit(doc)
    ckpt.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=re.escape(text)):
        optimize(None, None, resume=ckpt, evaluator=Counting(smooth))


def test_a_checkpoint_whose_results_were_edited_does_not_replay(tmp_path):
    ckpt = _checkpoint(tmp_path)
    doc = json.loads(ckpt.read_text())
    doc["cache"]["results"][0]["metrics"]["f3"] += 1.0
    ckpt.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="does not replay: its generation 0 differs"):
        optimize(None, None, resume=ckpt, evaluator=Counting(smooth))


def test_pareto_mask():
    obj = np.array([[1, 5], [2, 4], [1.5, 3], [3, 1], [0.5, 5]])
    assert pareto_mask(obj).tolist() == [True, True, False, True, False]


def test_bad_settings():
    with pytest.raises(InputError, match="unknown fitness 'f4'"):
        GASettings(fitness="f4")
    with pytest.raises(InputError, match="`population` must be >= 2"):
        GASettings(population=1)
    with pytest.raises(InputError, match="`generations` must be >= 1"):
        GASettings(generations=0)
    with pytest.raises(InputError, match="`objectives` needs two or more"):
        GASettings(objectives=("transient", "wobble"))
    with pytest.raises(InputError, match="`patience` does not apply to `method='ga'` `mode='paper'`"):
        GASettings(mode="paper", patience=3)
    with pytest.raises(InputError, match="`stall_tolerance` does not apply to `method='ga'` `mode='default'`"):
        GASettings(stall_tolerance=0.0)
    with pytest.raises(InputError, match="`selection`, `elitism` does not apply to `method='de'`"):
        GASettings(method="de", selection="rws", elitism=1)
    with pytest.raises(InputError, match="`selection` does not apply to .*NSGA-II"):
        GASettings(objectives=("transient", "steady"), selection="rws")
    with pytest.raises(InputError, match="`mode='paper'` is the paper's GA"):
        GASettings(method="de", mode="paper")
    with pytest.raises(InputError, match="`population` must be >= 5 for `method='de'`"):
        GASettings(method="de", population=4)


def test_small_real_run_improves_on_the_original_design_and_export_reproduces_it(twin_model, tmp_path):
    j, x = tmp_path / "ga.json", tmp_path / "best.xml"
    assert main(["optimize", "--fitness", "f3", "--population", "12", "--generations", "6", "--seed", "1",
                 "--machine", "model", "--json", str(j), "--export", str(x), "--quiet"]) == 0
    r = json.loads(j.read_text())
    assert {"best", "history", "termination", "evaluations", "seed", "settings"} <= set(r)
    assert set(r["history"][0]) >= {"generation", "best_fitness", "mean_fitness", "total_fitness", "dead",
                                    "evaluations"}
    original = evaluate(twin_model, [PRESETS["paper"]])[0]
    assert r["best"]["fitness"] > original.f3
    j2 = tmp_path / "sim.json"
    assert main(["simulate", "--model", str(x), "--json", str(j2)]) == 0
    assert json.loads(j2.read_text())["metrics"] == r["best"]["metrics"]


def test_nsga2_writes_a_non_dominated_front(tmp_path):
    j, c = tmp_path / "moo.json", tmp_path / "front.csv"
    assert main(["optimize", "--objectives", "transient,steady", "--population", "10", "--generations", "3",
                 "--json", str(j), "--pareto", str(c), "--quiet", "--duration", "12"]) == 0
    front = json.loads(j.read_text())["pareto"]
    assert front and len(c.read_text().splitlines()) == 1 + len(front)
    obj = np.array([[1 / f["span_tr_m"], 1 / f["span_st_m"]] for f in front])
    assert pareto_mask(obj).all()


@pytest.mark.parametrize("argv, text", [
    (["--fitness", "f9"], "unknown fitness 'f9'"),
    (["--population", "1"], "--population must be >= 2"),
    (["--generations", "0"], "--generations must be >= 1"),
    (["--space", "nope.toml"], "neither paper, continuous nor an existing TOML file"),
    (["--patience", "4", "--mode", "paper"], "--patience does not apply to --method ga --mode paper"),
    (["--method", "de", "--de-mutation", "0.4:x"], "--de-mutation must be F or LOW:HIGH"),
    (["--method", "de", "--de-mutation", "1.5:0.5"], "--de-mutation must be F or LOW:HIGH with 0 <= LOW <= HIGH"),
    (["--method", "de", "--crossover", "uniform"], "--crossover does not apply to --method de"),
])
def test_bad_input_exits_2(argv, text, cli):
    rc, _, err = cli("optimize", *argv)
    assert rc == 2 and text in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("toml, text", [
    ("[k]\nlow = 7000\nhigh = 5000\n", "[k] needs low < high"),  # the reader sweep files share
    ("[k\nlow = 1\n", "does not parse"),
    ("[q]\nlow = 1\nhigh = 2\n", "unknown design variable"),
])
def test_bad_space_files_exit_2(tmp_path, toml, text, cli):
    f = tmp_path / "space.toml"
    f.write_text(toml)
    rc, _, err = cli("optimize", "--space", str(f))
    assert rc == 2 and text in err and len(err.strip().splitlines()) == 1


def test_sigterm_keeps_what_was_found_and_resume_finishes(tmp_path):
    import signal
    import time

    ckpt, j, j2 = tmp_path / "c.ckpt", tmp_path / "part.json", tmp_path / "done.json"
    args = ["--population", "8", "--generations", "40", "--patience", "0", "--polish-after", "0", "--seed", "2",
            "--quiet"]
    p = subprocess.Popen([sys.executable, "-m", "twin", "optimize", *args, "--checkpoint", str(ckpt),
                          "--json", str(j)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not ckpt.exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    part = json.loads(j.read_text())
    assert part["termination"]["reason"].startswith("interrupted") and part["history"]
    assert subprocess.run([sys.executable, "-m", "twin", "optimize", "--resume", str(ckpt), "--json", str(j2),
                           "--quiet"], capture_output=True).returncode == 0
    done = json.loads(j2.read_text())
    assert done["termination"]["rule"] == "budget" and len(done["history"]) == 40  # 40 populations
    assert done["evaluations"] == done["budget"] == 8 * 40  # each of them 8 designs not simulated before
    assert done["history"][:len(part["history"])] == part["history"]


def test_optimize_and_sweep_record_what_they_found(tmp_path):
    """The .rrd holds one point per generation, the best run, and the population in design space."""
    from twin.recording import RecordingReader

    j, rrd = tmp_path / "ga.json", tmp_path / "ga.rrd"
    assert main(["optimize", "--population", "6", "--generations", "3", "--seed", "4", "--quiet", "--duration", "6",
                 "--transient", "0:3", "--steady", "4:6", "--json", str(j), "--record", str(rrd)]) == 0
    r = json.loads(j.read_text())
    rec = RecordingReader(rrd)
    gens, best = rec.series("fitness/best", "generation")
    assert list(gens) == [g["generation"] for g in r["history"]]
    assert np.allclose(best, [g["best_fitness"] for g in r["history"]], rtol=1e-12)
    assert any(e.startswith("/best/") for e in rec.entities) and any("design_space" in e for e in rec.entities)
    sw, srrd = tmp_path / "sw.csv", tmp_path / "sw.rrd"
    assert main(["sweep", "--lhs", "8", "--seed", "2", "--out", str(sw), "--record", str(srrd), "--no-progress",
                 "--duration", "6", "--transient", "0:3", "--steady", "4:6"]) == 0
    rec = RecordingReader(srrd)
    _, best = rec.series("fitness/best", "designs")  # a sweep's timeline: the designs it ran
    from twin.studies import sweep as sweep_mod
    rows = sweep_mod.read_results(sw)
    feasible = (rows["status"] == "ok") & rows["stepping_ok"]
    assert best[0] == pytest.approx(rows["f3"][feasible].max(), rel=1e-12)


def test_bad_record_path_is_refused_before_the_run(tmp_path, cli):
    rc, _, err = cli("optimize", "--record", str(tmp_path / "x.txt"))
    assert rc == 2 and "must end in .rrd" in err and len(err.strip().splitlines()) == 1


def test_resume_writes_the_checkpointed_model_not_the_default(tmp_path):
    ckpt, x = tmp_path / "c.ckpt", tmp_path / "best.xml"
    short = ["--duration", "6", "--transient", "0:3", "--steady", "4:6", "--quiet"]
    assert main(["optimize", "--model", "washer3d", "--population", "4", "--generations", "1", "--checkpoint",
                 str(ckpt), *short]) == 0
    assert main(["optimize", "--resume", str(ckpt), "--export", str(x), "--quiet"]) == 0
    assert 'model="washer3d"' in x.read_text()


def test_a_diverged_resonance_sweep_is_an_error_not_a_result(twin_model):
    from twin.core.errors import DivergedError
    from twin.studies.modes import sweep_resonances
    from twin.sim.simulation import SimOptions

    # A 50 ms step makes the drum servo unstable under RK4 (kv dt / I = 15 > 2.8): the sweep diverges.
    with pytest.raises(DivergedError, match="sweep diverged"):
        sweep_resonances(twin_model, sweep_s=20.0, options=SimOptions(timestep_s=0.05))


def test_options_given_with_resume_are_refused_not_ignored(tmp_path, capsys):
    from twin.cli import main

    assert main(["optimize", "--resume", str(tmp_path / "ga.ckpt"), "--population", "8", "--set", "k=5200"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--population, --set would be ignored" in err[0]
