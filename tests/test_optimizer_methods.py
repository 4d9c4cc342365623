"""The default GA against random search's exact rank, the paper mode bit for bit as at 1f8e151,
the best design ever evaluated, generations as users read them, DE, and local = Dask."""

import hashlib
import itertools
import json
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from test_optimize import SPACE, Counting, smooth
from twin.cli import main
from twin.core.machine import Machine
from twin.core.metrics import METRIC_KEYS
from twin.studies.optimize import GASettings, optimize
from twin.core.space import PAPER_LEVELS, DesignSpace, Gene
from twin.studies.truth import Lookup, RandomSearch, Ranking, fitness_column

REFERENCE = json.loads((Path(__file__).parent / "data" / "paper_ga_1f8e151.json").read_text())


def _population_hash(result) -> str:
    return hashlib.sha256(b"".join(rows.astype("<f8").tobytes() + fit.astype("<f8").tobytes()
                                   for rows, fit in result.populations)).hexdigest()


@pytest.mark.parametrize("ref", REFERENCE["synthetic"], ids=lambda r: str(r["case"]))
def test_paper_mode_reproduces_the_ga_of_1f8e151_bit_for_bit(ref):
    case = ref["case"]
    kw = {k: v for k, v in case.items() if k not in ("dead", "flat")}
    fn = (lambda d: 100.0) if case.get("flat") else smooth
    dead = (lambda d: d.k > 6000) if case.get("dead") else (lambda d: False)
    r = optimize(None, SPACE, GASettings(mode="paper", **kw), machine=Machine(), evaluator=Counting(fn, dead))
    assert [g.as_dict() for g in r.history] == ref["history"]
    assert r.best_design.as_dict() == ref["best_design"] and r.best_fitness == ref["best_fitness"]
    assert r.termination == ref["termination"] and r.evaluations == ref["evaluations"]
    assert _population_hash(r) == ref["populations_sha256"]


def _same(a, b, rel: float = 1e-12) -> bool:
    """Equal, floats to `rel`: MuJoCo releases may reorder a sum (4.0.1 -> 4.1.0 moved fitness values
    by ~3e-15 relative); every decision the GA takes from them must still come out the same."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], rel) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, rel) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=rel, abs_tol=1e-300)
    return a == b


def test_paper_mode_on_the_real_twin_reproduces_1f8e151(tmp_path):
    """The paper mode's GA on the real twin: every design, generation, evaluation count and the
    termination exactly as recorded; the physics' floats to 1e-12 (see _same)."""
    ref = REFERENCE["cli"][0]
    j = tmp_path / "paper.json"
    assert main([*ref["argv"], "--mode", "paper", "--json", str(j)]) == 0
    r = json.loads(j.read_text())
    assert r["termination"] == ref["result"]["termination"] and r["evaluations"] == ref["result"]["evaluations"]
    assert [g["best_design"] for g in r["history"]] == [g["best_design"] for g in ref["result"]["history"]]
    assert _same(r["history"], ref["result"]["history"]), "history"
    best, want = r["best"], ref["result"]["best"]
    assert best["design"] == want["design"] and _same(best["fitness"], want["fitness"])
    # Measures added since (spin-up time, ...) are new keys; every measure recorded then is unchanged.
    assert _same({k: best["metrics"][k] for k in want["metrics"]}, want["metrics"])


# -- a synthetic 4^6 grid shaped like the real one: f compressed into ~50..83, a quarter dead -------------
GRID = DesignSpace(tuple(Gene(n, lv[0], lv[-1], tuple(np.linspace(lv[0], lv[-1], 4))) for n, lv in
                         PAPER_LEVELS.items()), SPACE.base, "synthetic4")


def synthetic_grid() -> dict[str, np.ndarray]:
    codes = np.array(list(itertools.product(range(4), repeat=6)), float)
    u = codes / 3.0
    rng = np.random.default_rng(7)
    f3 = (68 + 6 * (1 - u[:, 0]) + 4 * u[:, 1] + 3 * np.sin(2.5 * u[:, 2] + 1.7 * u[:, 3])
          + 2 * u[:, 4] * u[:, 5] - 3 * (u[:, 3] - 0.6) ** 2 + rng.normal(0, 1.0, len(u)))
    ok = ~((u[:, 0] > 0.5) & (u[:, 1] < 0.5)) & (rng.random(len(u)) > 0.05)
    cols = {k: np.ones(len(u)) for k in METRIC_KEYS}
    cols.update(f1=f3, f2=f3, f3=f3, stepping_ok=ok, status=np.array(["ok"] * len(u), object),
                index=np.arange(len(u)))
    for j, g in enumerate(GRID.genes):
        cols[g.name] = np.asarray(g.levels)[codes[:, j].astype(int)]
    return cols


def test_defaults_beat_random_search_and_the_paper_mode_on_a_small_grid():
    cols = synthetic_grid()
    ranking = Ranking(fitness_column(cols, "f3"))
    random = RandomSearch(ranking)
    lookup = Lookup(cols, GRID)
    out = {}
    for label, kw in (("default", {}), ("paper", {"mode": "paper"}), ("de", {"method": "de"})):
        ranks, p_random, expected = [], [], []
        for seed in range(8):
            lookup.asked = []
            r = optimize(None, GRID, GASettings(population=20, generations=15, seed=seed, **kw), machine=Machine(),
                         evaluator=lookup)
            ranks.append(ranking.of(r.best_fitness))
            p_random.append(random.at_least_as_good(len(lookup.asked), ranks[-1]))
            expected.append(random.expected(len(lookup.asked)))  # at the same number of simulations
        out[label] = (np.mean(ranks), np.mean(p_random), np.mean(expected))
    mean_rank, p, expected = out["default"]
    assert mean_rank < expected / 2 and p < 0.3, out  # random search itself: mean ~ expected, p >= 0.5
    assert out["de"][0] < out["de"][2] / 2, out
    assert mean_rank < out["paper"][0], out


def test_random_search_rank_is_exact_against_enumeration():
    """The closed form against every possible draw of a small grid; and on a 4,096-design grid, against
    the exact integer binomials."""
    fitness = np.array([0.0, 5.0, 3.0, 3.0, 0.0, 7.0, 1.0, 0.0])  # 5 feasible, one tie; rank 6 = none drawn
    ranking = Ranking(fitness)
    assert ranking.rank.tolist() == [6, 2, 3, 3, 6, 1, 5, 6]
    rs = RandomSearch(ranking)
    for n in range(len(fitness) + 1):
        best = [min(ranking.rank[list(s)], default=6) for s in itertools.combinations(range(8), n)]
        exact = Fraction(sum(best), len(best))
        assert rs.expected(n) == pytest.approx(float(exact), rel=1e-12)
        for r in range(1, 7):
            assert rs.at_least_as_good(n, r) == pytest.approx(sum(b <= r for b in best) / len(best), abs=1e-12)
        cdf = np.cumsum([sum(b == r for b in best) for r in range(1, 7)]) / len(best)
        assert rs.median(n) == 1 + int(np.flatnonzero(cdf >= 0.5)[0])
    big = RandomSearch(Ranking(fitness_column(synthetic_grid(), "f3")))
    m = np.searchsorted(big._ranks, np.arange(1, big.F + 2), side="left")
    for n in (1, 161, 4000):
        exact = [math.comb(big.N - int(k), n) / math.comb(big.N, n) for k in m]
        assert big.survival(n) == pytest.approx(exact, rel=1e-9, abs=1e-300)


def rugged(d):
    return 100.0 + 5 * np.sin(d.k / 300.0) * np.cos(d.c / 40.0) + 30 * d.xs - 20 * abs(d.zd - 0.13)


@pytest.mark.parametrize("kw", [{}, {"method": "de"}, {"mutation_probability": 0.6, "elitism": 1}])
def test_the_returned_design_is_the_best_evaluated(kw):
    ev = Counting(rugged, dead=lambda d: d.c < 170)
    r = optimize(None, SPACE, GASettings(population=10, generations=12, seed=1, patience=0, **kw), machine=Machine(),
                 evaluator=ev)
    fit = [rugged(SPACE.design(t)) if SPACE.design(t).c >= 170 else 0.0 for t in ev.seen]
    best_fit = max(fit)
    best = ev.seen[fit.index(best_fit)]  # the first of equals, in the order they were simulated
    assert r.best_fitness == best_fit and r.best_design.as_tuple() == best
    assert r.best_evaluation == ev.seen.index(best) + 1
    assert r.termination["rule"] == ("cap" if kw.get("method") == "de" else "budget")


def test_generations_count_populations_in_the_default_mode_and_the_cap_in_the_paper_mode():
    ga = optimize(None, SPACE, GASettings(population=6, generations=15, patience=0, polish_after=0), machine=Machine(),
                  evaluator=Counting(smooth))
    de = optimize(None, SPACE, GASettings(population=6, generations=15, patience=0, method="de"), machine=Machine(),
                  evaluator=Counting(smooth))
    paper = optimize(None, SPACE, GASettings(population=6, generations=15, mode="paper", stall_tolerance=0.0),
                     machine=Machine(), evaluator=Counting(smooth))
    assert len(ga.history) == len(de.history) == 15 == ga.termination["populations_evaluated"]
    assert len(paper.history) == 16 and paper.termination == {"stage": 2, "generation": 15, "reason": paper.termination[
        "reason"]}
    one = optimize(None, SPACE, GASettings(population=6, generations=1), machine=Machine(), evaluator=Counting(smooth))
    assert len(one.history) == 1 and one.evaluations == 6


def test_patience_stops_once_the_best_has_not_improved():
    r = optimize(None, SPACE, GASettings(population=8, generations=60, patience=4, seed=2), machine=Machine(),
                 evaluator=Counting(lambda d: 100.0 + (d.k < 5200)))
    best = [g.best_fitness for g in r.history]
    first = best.index(max(best))
    assert r.termination["rule"] == "patience" and r.termination["generation"] == first + 4 == len(best) - 1


def test_the_same_seed_gives_the_same_result_on_local_and_dask_backends():
    pytest.importorskip("distributed")
    from twin import load_model
    from twin.evaluation.backend import DaskBackend
    from twin.core.metrics import Windows
    from twin.core.profiles import SpinProfile

    twin = load_model()
    space = twin.space()
    kw = dict(profile=SpinProfile(duration_s=6.0), windows=Windows((0.0, 3.0), (4.0, 6.0)))
    settings = [GASettings(population=6, generations=3, seed=5), GASettings(population=6, generations=3, seed=5,
                                                                            method="de")]
    local = [optimize(twin, space, s, **kw) for s in settings]
    with DaskBackend(workers=2) as backend:
        dask = [optimize(twin, space, s, evaluator=backend, **kw) for s in settings]
    for a, b in zip(local, dask):
        assert [g.as_dict() for g in a.history] == [g.as_dict() for g in b.history]
        assert a.best_design == b.best_design and a.best_metrics == b.best_metrics


@pytest.mark.parametrize("method", ["ga", "de"])
def test_a_wholly_dead_start_keeps_searching(method):
    """Dead members score 0 (DE: energy 0, its penalty); equal energies must not end a DE run."""
    alive = lambda d: d.k > 7000 and d.c > 350  # noqa: E731  (1 in 16 designs)
    ev = Counting(smooth, dead=lambda d: not alive(d))
    r = optimize(None, SPACE, GASettings(population=6, generations=40, seed=1, method=method, patience=0),
                 machine=Machine(), evaluator=ev)
    assert r.history[0].dead == len(r.populations[0][0]) and r.history[0].evaluations == 6
    assert len(r.history) == 40 if method == "de" else r.evaluations == r.budget == 240
    assert alive(r.best_design) and r.best_fitness > 0


def test_every_generation_simulates_population_new_designs_within_the_budget():
    """Fresh children: each generation adds exactly `population` designs never simulated before; the budget
    (population x generations) is spent to the design, on a grid and on a continuous space."""
    import twin.core.space as space_mod

    for space in (SPACE, space_mod.continuous()):
        ev = Counting(smooth)
        r = optimize(None, space, GASettings(population=7, generations=9, seed=4, patience=0, polish_after=0),
                     machine=Machine(), evaluator=ev)
        assert len(ev.seen) == len(set(ev.seen)) == r.evaluations == r.budget == 63
        assert [g.evaluations for g in r.history] == [7 * (i + 1) for i in range(9)]
        assert r.termination["rule"] == "budget"


def test_a_small_grid_is_simulated_to_its_last_design_and_no_further():
    tiny = DesignSpace(tuple(Gene(n, lv[0], lv[-1], (lv[0], lv[-1])) for n, lv in PAPER_LEVELS.items()), SPACE.base)
    ev = Counting(smooth)
    r = optimize(None, tiny, GASettings(population=10, generations=20, seed=0, polish_after=0), machine=Machine(),
                 evaluator=ev)
    assert len(ev.seen) == len(set(ev.seen)) == 64 and r.termination["rule"] == "exhausted"


def test_the_polish_ends_on_a_design_no_neighbour_beats():
    """Once the GA stalls, the coordinate search climbs to a local optimum of the grid: every design one
    level away in one gene was simulated and none is better."""
    from twin.studies.optimize import search

    ev = Counting(rugged)
    r = optimize(None, SPACE, GASettings(population=8, generations=30, seed=5, polish_after=2), machine=Machine(),
                 evaluator=ev)
    assert r.polish and any(p["done"] for p in r.polish)
    assert len(ev.seen) == len(set(ev.seen)) <= r.budget
    seen = set(ev.seen)
    for nb in search.neighbours(SPACE, SPACE.vector(r.best_design), search.first_steps(SPACE)):
        d = SPACE.design(nb)
        assert d.as_tuple() in seen and rugged(d) <= r.best_fitness


# Published in docs/optimisation.md ("The test's small grid"), by python scripts/optimizer_benchmark.py.
SMALL_GRID_RANK = {"median": 1.0, "worst": 2}


def test_the_default_holds_its_published_rank_on_a_small_grid_simulated_exhaustively():
    """washer2d's k, c and zd at 3 levels (27 designs, 6 s runs, the rig machine), every design simulated
    here; the default GA at 4 x 3 (12 simulations), seeds 0-15, ranked among the feasible ones."""
    from twin import load_model
    from twin.cli.common import default_machine
    from twin.core.metrics import Windows
    from twin.core.profiles import SpinProfile
    from twin.evaluation.local import evaluate

    twin = load_model()
    genes = tuple(Gene(g.name, g.low, g.high, tuple(np.linspace(g.low, g.high, 3)))
                  for g in twin.space().genes if g.name in ("k", "c", "zd"))
    space = DesignSpace(genes, twin.design, "small")
    rows = list(space.grid())
    metrics = evaluate(twin, space.designs(rows), default_machine(twin, None), SpinProfile(duration_s=6.0),
                       Windows((0.0, 3.0), (4.0, 6.0)))
    table = {space.design(r).as_tuple(): m for r, m in zip(rows, metrics)}
    ranking = Ranking(np.array([m.fitness("f3") for m in metrics]))
    ranks = []
    for seed in range(16):
        asked = []

        def lookup(designs):
            asked.extend(designs)
            return [table[d.as_tuple()] for d in designs]

        r = optimize(None, space, GASettings(population=4, generations=3, seed=seed), machine=Machine(),
                     evaluator=lookup)
        assert len(asked) == len(set(asked)) == 12
        ranks.append(ranking.of(r.best_fitness))
    assert np.median(ranks) <= SMALL_GRID_RANK["median"] and max(ranks) <= SMALL_GRID_RANK["worst"], ranks
