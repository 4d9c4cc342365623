"""The default GA's own moves, on gene vectors: a space-filling first population, children made new
(a child that repeats a design already simulated is mutated until it is not), and the coordinate
search that polishes the best design. Pure functions of the space, a random generator and what has
been simulated, so a run stays deterministic in its seed.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from twin.core.space import DesignSpace

RANDOM_TRIES = 200  # single-gene mutations, then uniform draws, before a grid is searched for the designs left
POLISH_STEP = 0.1  # a continuous gene's first polish step, as a share of its range
POLISH_MIN_STEP = 1e-3  # ... and the step below which the polish of that best design is done
FRONT_GENERATIONS = 8  # NSGA-II: the last this many generations' budget goes to the front's neighbours


def snap(space: DesignSpace, u: np.ndarray) -> np.ndarray:
    """Points of the unit cube (rows) as gene values: a level gene's nearest level, a range scaled."""
    x = np.empty_like(u, dtype=float)
    for j, g in enumerate(space.genes):
        if g.discrete:
            lv = np.asarray(g.levels, float)
            x[:, j] = lv[np.minimum((u[:, j] * len(lv)).astype(int), len(lv) - 1)]
        else:
            x[:, j] = g.low + u[:, j] * (g.high - g.low)
    return x


def initial_population(space: DesignSpace, n: int, seed: int, key: Callable[[np.ndarray], tuple]) -> np.ndarray:
    """n distinct designs from a Latin hypercube (each level of a gene as often as n allows); fewer
    when the space has fewer designs."""
    rng = np.random.default_rng(seed)
    d = len(space.genes)
    u = (np.column_stack([rng.permutation(n) for _ in range(d)]) + rng.random((n, d))) / n  # a Latin hypercube
    rows = snap(space, u)
    out, seen = [], set()
    for row in rows:
        k = key(row)
        if k in seen:
            row = fresh_row(space, row, lambda r: key(r) in seen, rng)
            if row is None:
                continue
            k = key(row)
        seen.add(k)
        out.append(row)
    return np.array(out, float)


def _mutate_one(space: DesignSpace, row: np.ndarray, rng: np.random.Generator) -> None:
    j = int(rng.integers(len(space.genes)))
    g = space.genes[j]
    if g.discrete:
        others = [v for v in g.levels if v != row[j]]
        row[j] = others[int(rng.integers(len(others)))]
    else:
        row[j] = rng.uniform(g.low, g.high)


def fresh_row(space: DesignSpace, row: np.ndarray, seen: Callable[[np.ndarray], bool], rng: np.random.Generator,
              left: int | None = None) -> np.ndarray | None:
    """row changed until seen(row) is False: one more random gene mutated at a time (so a child
    stays near its parents), then uniform draws, then (a grid) a design not yet seen chosen at
    random. None when nothing is left: left, the designs of the space not yet seen, is 0."""
    row = np.array(row, float)
    if left == 0:
        return None
    for i in range(RANDOM_TRIES):
        if i < RANDOM_TRIES // 2:
            _mutate_one(space, row, rng)
        else:
            row = snap(space, rng.random((1, len(space.genes))))[0]
        if not seen(row):
            return row
    if not all(g.discrete for g in space.genes):
        return None
    rest = [r for r in itertools.product(*(g.levels for g in space.genes)) if not seen(np.asarray(r, float))]
    return np.asarray(rest[int(rng.integers(len(rest)))], float) if rest else None


def neighbours(space: DesignSpace, centre: np.ndarray, steps: np.ndarray) -> list[np.ndarray]:
    """The coordinate neighbours of centre: each gene one level down and up (a grid), or the
    centre -/+ its step, kept inside the range (a continuous gene)."""
    out = []
    for j, g in enumerate(space.genes):
        if g.discrete:
            lv = np.asarray(g.levels, float)
            k = int(np.abs(lv - centre[j]).argmin())
            values = [lv[i] for i in (k - 1, k + 1) if 0 <= i < len(lv)]
        else:
            values = [v for v in (max(g.low, centre[j] - steps[j]), min(g.high, centre[j] + steps[j]))
                      if v != centre[j]]
        for v in values:
            row = np.array(centre, float)
            row[j] = v
            out.append(row)
    return out


def first_steps(space: DesignSpace) -> np.ndarray:
    return np.array([0.0 if g.discrete else POLISH_STEP * (g.high - g.low) for g in space.genes])


def steps_done(space: DesignSpace, steps: np.ndarray) -> bool:
    """Whether every continuous gene's step has shrunk below POLISH_MIN_STEP of its range."""
    return all(g.discrete or steps[j] < POLISH_MIN_STEP * (g.high - g.low) for j, g in enumerate(space.genes))


def pair_neighbours(space: DesignSpace, centre: np.ndarray) -> list[np.ndarray]:
    """The designs two genes away on a grid: every pair of genes, each one level down or up (the moves
    along a ridge that a one-gene step cannot follow, e.g. two anchors that must move together)."""
    lv = [np.asarray(g.levels, float) for g in space.genes]
    k = [int(np.abs(v - centre[j]).argmin()) for j, v in enumerate(lv)]
    out = []
    for a, b in itertools.combinations(range(len(lv)), 2):
        for da in (-1, 1):
            for db in (-1, 1):
                if 0 <= k[a] + da < len(lv[a]) and 0 <= k[b] + db < len(lv[b]):
                    row = np.array(centre, float)
                    row[a], row[b] = lv[a][k[a] + da], lv[b][k[b] + db]
                    out.append(row)
    return out
