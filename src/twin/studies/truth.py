"""Exhaustive truth for optimiser benchmarks: a swept grid's metrics as a lookup evaluator, the rank of
a design among the grid's feasible designs, and random search's exact rank distribution.

With every design of a grid simulated once (twin.studies.sweep.run_sweep), an optimiser run on that grid
needs no further simulation: Lookup hands optimize(evaluator=...) the stored Metrics and records
the order in which designs were asked for, so "best after n simulations" can be read off a run.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.special import gammaln

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.metrics import METRIC_KEYS, Metrics, feasible
from twin.core.space import DesignSpace


@dataclasses.dataclass
class Lookup:
    """optimize(evaluator=...) over a grid swept once: designs on the grid -> their stored Metrics.

    columns: run_sweep's columns (one row per grid design); space: the grid's (all genes discrete).
    `asked` collects the row of every design asked for, in order (optimize asks each design once).
    """

    columns: dict[str, np.ndarray]
    space: DesignSpace
    asked: list[int] = dataclasses.field(default_factory=list)

    def __post_init__(self):
        if not all(g.discrete for g in self.space.genes):
            raise InputError("a lookup needs a grid: every gene with levels")
        self._levels = [np.asarray(g.levels, float) for g in self.space.genes]
        codes = np.stack([self._codes(j, self.columns[g.name]) for j, g in enumerate(self.space.genes)], axis=1)
        self._row = {tuple(c): i for i, c in enumerate(codes.tolist())}
        if len(self._row) != len(codes):
            raise InputError("the grid holds a design twice")

    def _codes(self, j: int, values) -> np.ndarray:
        lv = self._levels[j]
        values = np.asarray(values, float)
        code = np.abs(values[:, None] - lv[None, :]).argmin(axis=1)
        off = np.abs(values - lv[code]) > 1e-9 * max(1.0, float(np.abs(lv).max()))
        if off.any():
            raise InputError(f"{self.space.genes[j].name}={values[off][0]!r} is not a level of the grid")
        return code

    def rows(self, designs: list[Design]) -> list[int]:
        values = np.array([[getattr(d, g.name) for g in self.space.genes] for d in designs], float).reshape(-1, len(
            self.space.genes))
        codes = np.stack([self._codes(j, values[:, j]) for j in range(len(self.space.genes))], axis=1)
        out = []
        for d, c in zip(designs, codes.tolist()):
            if tuple(c) not in self._row or any(getattr(d, n) != v for n, v in self.space.base.as_dict().items()
                                                if n not in self.space.names):
                raise InputError(f"design {d.as_dict()} is not on the grid")
            out.append(self._row[tuple(c)])
        return out

    def metrics(self, i: int) -> Metrics:
        c = self.columns
        return Metrics(**{k: (bool(c[k][i]) if k == "stepping_ok" else float(c[k][i])) for k in METRIC_KEYS},
                       status=str(c["status"][i]))

    def __call__(self, designs: list[Design]) -> list[Metrics]:
        rows = self.rows(designs)
        self.asked.extend(rows)
        return [self.metrics(i) for i in rows]


def fitness_column(columns: dict[str, np.ndarray], fitness: str) -> np.ndarray:
    """Each grid row's fitness as the GA scores it (0 for a dead design: diverged or stepping)."""
    live = feasible(columns["status"], columns["stepping_ok"])
    f = np.asarray(columns[fitness], float)
    return np.where(live & np.isfinite(f), f, 0.0)


class Ranking:
    """Ranks among a grid's feasible designs: 1 + the number strictly better; a dead design ranks F + 1."""

    def __init__(self, fitness: np.ndarray):
        f = np.asarray(fitness, float)
        self.fitness = f
        self.live = np.sort(f[f > 0])[::-1]  # feasible fitness values, best first
        self.feasible = len(self.live)
        # rank of every row (dead rows: F + 1)
        self.rank = np.where(f > 0, 1 + np.searchsorted(-self.live, -f, side="left"), self.feasible + 1)

    def of(self, value: float) -> int:
        return int(1 + np.sum(self.live > value)) if value > 0 else self.feasible + 1

    def best_after(self, asked: list[int]) -> np.ndarray:
        """Rank of the best design among the first n asked, for n = 1..len(asked)."""
        return np.minimum.accumulate(self.rank[np.asarray(asked, np.int64)]) if asked else np.zeros(0, np.int64)


class RandomSearch:
    """Random search's exact rank: n distinct designs drawn uniformly without replacement from the N of
    the grid; its result is the best feasible design drawn (rank F + 1 when none is feasible).

    P(R >= r) = C(N - m_r, n) / C(N, n), m_r = the number of designs ranked better than r: the
    closed form (log-gamma, to ~1e-12 relative), no sampling.
    """

    def __init__(self, ranking: Ranking):
        self.N = len(ranking.fitness)
        self.F = ranking.feasible
        self._ranks = np.sort(ranking.rank[ranking.fitness > 0])

    def survival(self, n: int) -> np.ndarray:
        """P(R >= r) for r = 1 .. F + 1 (index r - 1)."""
        if not 0 <= n <= self.N:
            raise InputError(f"random search draws 0..{self.N} designs, got {n}")
        m = np.searchsorted(self._ranks, np.arange(1, self.F + 2), side="left")  # ranked better than r
        rest = self.N - m  # designs not ranked better than r; C(rest, n) = 0 when rest < n
        log_c = gammaln(rest + 1.0) - gammaln(np.maximum(rest - n, 0) + 1.0) - gammaln(n + 1.0)
        log_total = gammaln(self.N + 1.0) - gammaln(self.N - n + 1.0) - gammaln(n + 1.0)
        return np.where(rest >= n, np.exp(log_c - log_total), 0.0)

    def expected(self, n: int) -> float:
        return float(self.survival(n).sum())

    def median(self, n: int) -> int:
        """Smallest r with P(R <= r) >= 1/2."""
        s = np.append(self.survival(n), 0.0)  # P(R >= r) for r = 1 .. F + 2
        return int(np.flatnonzero(1.0 - s[1:] >= 0.5)[0] + 1)

    def at_least_as_good(self, n: int, rank: int) -> float:
        """P(R <= rank): the chance random search with n draws does at least as well as `rank`."""
        s = self.survival(n)
        return 1.0 - (float(s[rank]) if rank < len(s) else 0.0)
