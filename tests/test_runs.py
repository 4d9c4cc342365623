"""The one evaluation seam: Runs (the one broadcast), Scored results and Evaluators, and wrappers made
of any evaluator."""

import pytest

from twin.core.design import PRESETS, Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.metrics import Metrics, Scored, Windows
from twin.core.profiles import SpinProfile
from twin.core.runs import Runs
from twin.evaluation import loads as loads_mod
from twin.evaluation.backend import LocalBackend
from twin.evaluation.evaluator import Evaluator
from twin.evaluation.genes import NOT_STEADY, ProfileGenes, Steady
from twin.evaluation.local import evaluate

SHORT = SpinProfile(rpm=900, tau_s=0.3, duration_s=3.0)
WINDOWS = Windows(transient=(0.0, 1.5), steady=(2.0, 3.0))


def test_runs_broadcast_one_way_everywhere():
    a, b = PRESETS["paper"], PRESETS["paper-f3"]
    m, heavy = Machine(), Machine().replace(unbalance_mass_kg=1.0)
    p, q = SpinProfile(), SpinProfile(rpm=1000)
    r = Runs.of([a, b], m, None)
    assert r.designs == (a, b) and r.machines == (m, m) and r.profiles == (SpinProfile(), SpinProfile())
    assert r.shared_profile is not None and len(r) == 2
    r = Runs.of(a, [m, heavy], [p, q])
    assert r.designs == (a, a) and r.machines == (m, heavy) and r.profiles == (p, q) and r.shared_profile is None
    r = Runs.of(a, m, [p, q, p])  # one pair against a list of profiles
    assert len(r) == 3 and r.designs == (a,) * 3 and r.distinct_profiles() == [p, q]
    assert Runs.of(None, None, p, design=a, machine=m).designs == (a,)
    assert [len(c) for c in Runs.of([a] * 5, m, p).chunks(2)] == [2, 2, 1]
    assert Runs.of([a, b, a], m, [p, q, p]).take([2, 0]).profiles == (p, p)
    with pytest.raises(InputError, match="got 2 designs and 3 machines; give one or the same number"):
        Runs.of([a, b], [m, m, m])
    with pytest.raises(InputError, match="got 2 profiles for 3 designs; give one or the same number"):
        Runs.of([a, b, a], m, [p, q])
    with pytest.raises(InputError, match="must share duration_s"):
        Runs.of([a, b], m, [p, SpinProfile(duration_s=5.0)])


def test_backends_are_evaluators_and_results_are_scored(twin_model):
    assert isinstance(LocalBackend(), Evaluator) and isinstance(Steady(LocalBackend()), Evaluator)
    dead = Metrics.failed()
    assert isinstance(dead, Scored) and not dead.feasible and dead.fitness("f3") == 0.0
    ls = loads_mod.from_dict({"case": [{"name": "nominal"}, {"name": "heavy", "unbalance_mass_kg": 1.0}]})
    r = loads_mod.evaluate_loads(twin_model, [PRESETS["paper"]], ls, None, SHORT, WINDOWS)[0]
    assert isinstance(r, Scored) and r.feasible == all(m.feasible for m in r.metrics)
    assert set(r.as_dict()) >= {"status", "f3"} and r.fitness("f3") == min(m.fitness("f3") for m in r.metrics)


def test_a_local_backend_broadcasts_as_evaluate_does(twin_model):
    """One design against a list of profiles: the same runs on a backend as in evaluate."""
    profiles = [SHORT, SHORT.replace(rpm=800)]
    here = evaluate(twin_model, [twin_model.design], None, profiles, WINDOWS)
    there = LocalBackend().evaluate(twin_model, twin_model.design, None, profiles, WINDOWS)
    assert [m.as_dict() for m in here] == [m.as_dict() for m in there] and len(here) == 2


def test_profile_genes_and_the_steady_screen_wrap_any_evaluator(twin_model):
    """Genes become each run's drive; a chunk whose every drive is unsteady never reaches the inner one."""
    calls = []

    class Counting(LocalBackend):
        def run_chunks(self, twin, chunks, windows, options):
            def seen():
                for c in chunks:
                    calls.append(len(c))
                    yield c
            yield from super().run_chunks(twin, seen(), windows, options)

    d = twin_model.design
    genes = [Design(d.as_dict() | {"profile.tau_s": tau}) for tau in (0.3, 3.0)]
    ev = ProfileGenes(Steady(Counting()))
    got = ev.evaluate(twin_model, genes, None, SHORT.replace(tau_s=1.0), WINDOWS)
    want = evaluate(twin_model, [d], None, SHORT, WINDOWS)[0]
    assert got[0].as_dict() == want.as_dict() and got[1].status == NOT_STEADY and calls == [1]
    calls.clear()
    assert [m.status for m in ev.evaluate(twin_model, genes[1:], None, SHORT, WINDOWS)] == [NOT_STEADY]
    assert calls == []
