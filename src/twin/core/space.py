"""Design spaces: a model's declared variables, the paper's 8 levels per gene (docs/paper.md, the gene levels),
continuous ranges, or a TOML file."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np

from twin.core.design import PAPER_VARIABLES, Design
from twin.core.errors import InputError, read_toml

# docs/paper.md, the gene levels: level i = 0..7 of each gene.
PAPER_LEVELS: dict[str, tuple[float, ...]] = {
    "k": tuple(5000 + i * 2500 / 7 for i in range(8)),
    "c": tuple(150 + i * 250 / 7 for i in range(8)),
    "xs": tuple(0.03 + i * 0.0143 for i in range(8)),
    "zs": tuple(0.09 + i * 0.0204 for i in range(8)),
    "xd": tuple(0.03 + i * 0.0143 for i in range(8)),
    "zd": tuple(0.10 + i * 0.01528 for i in range(8)),
}


@dataclasses.dataclass(frozen=True)
class Gene:
    """One design variable: discrete levels, or a continuous [low, high] interval."""

    name: str
    low: float
    high: float
    levels: tuple[float, ...] | None = None

    def __post_init__(self):
        if not (math.isfinite(self.low) and math.isfinite(self.high)) or self.low >= self.high:
            raise InputError(f"gene {self.name}: bounds need low < high, got low={self.low} high={self.high}")
        if self.levels is not None:
            lv = np.asarray(self.levels, float)
            if lv.size < 2 or not np.all(np.isfinite(lv)) or np.any(np.diff(lv) <= 0):
                raise InputError(f"gene {self.name}: levels must be 2 or more increasing numbers")

    @property
    def discrete(self) -> bool:
        return self.levels is not None


@dataclasses.dataclass(frozen=True)
class DesignSpace:
    """The genes an optimiser or sweep may vary, in the base design's variable order; the rest stay at `base`."""

    genes: tuple[Gene, ...]
    base: Design
    name: str = "custom"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(g.name for g in self.genes)

    def __post_init__(self):
        unknown = [g.name for g in self.genes if g.name not in self.base.names]
        if unknown:
            raise InputError(f"unknown design variable(s) {', '.join(unknown)}; the model's are "
                             f"{', '.join(self.base.names)}")
        if len(set(self.names)) != len(self.names):
            raise InputError(f"a design space names a variable twice: {', '.join(self.names)}")

    def design(self, values) -> Design:
        """Design from one vector of gene values (in self.names order)."""
        return self.base.replace(**{g.name: float(v) for g, v in zip(self.genes, values)})

    def designs(self, rows) -> list[Design]:
        return [self.design(r) for r in np.atleast_2d(np.asarray(rows, float))]

    def vector(self, design: Design) -> np.ndarray:
        return np.array([getattr(design, g.name) for g in self.genes])

    def size(self) -> float:
        return math.prod(len(g.levels) for g in self.genes) if all(g.discrete for g in self.genes) else math.inf

    def grid(self):
        """Every level combination (discrete genes only), as rows in itertools.product order."""
        if not all(g.discrete for g in self.genes):
            raise InputError("a grid needs levels for every gene (the space has continuous genes)")
        return itertools.product(*(g.levels for g in self.genes))

    def spread(self, n: int, seed: int = 0) -> list[Design]:
        """n designs over the genes' [low, high], as the engines' parity checks take them: both corners,
        the middle, then uniform random points (not snapped to levels), each of the genes alone."""
        lo = np.array([g.low for g in self.genes])
        hi = np.array([g.high for g in self.genes])
        rng = np.random.default_rng(seed)
        rows = [lo, hi, (lo + hi) / 2] + [lo + rng.random(len(self.genes)) * (hi - lo) for _ in range(n - 3)]
        return [Design.of(self.names, row) for row in rows[:n]]

    def lhs(self, n: int, seed: int) -> np.ndarray:
        """n Latin-hypercube samples over the genes' [low, high] (levels snap to the nearest)."""
        from scipy.stats import qmc

        if n < 1:
            raise InputError(f"a Latin hypercube needs N >= 1 samples, got {n}")
        u = qmc.LatinHypercube(d=len(self.genes), seed=seed).random(n)
        lo = np.array([g.low for g in self.genes])
        hi = np.array([g.high for g in self.genes])
        x = lo + u * (hi - lo)
        for j, g in enumerate(self.genes):
            if g.discrete:
                lv = np.asarray(g.levels)
                x[:, j] = lv[np.abs(x[:, j, None] - lv[None, :]).argmin(axis=1)]
        return x


def _paper_base(base: Design | None, what: str) -> Design:
    from twin.core.design import PRESETS

    base = base or PRESETS["paper"]
    if base.names != PAPER_VARIABLES:
        raise InputError(f"`space` {what} is the paper's genotype over {' '.join(PAPER_VARIABLES)}; this model's "
                         f"variables are {' '.join(base.names)} (use `space='model'` or a TOML file)")
    return base


def paper(base: Design | None = None) -> DesignSpace:
    """The paper's genotype: 3 bits per gene, 8 levels each (262,144 designs)."""
    return DesignSpace(tuple(Gene(n, lv[0], lv[-1], lv) for n, lv in PAPER_LEVELS.items()),
                       _paper_base(base, "paper"), "paper")


def continuous(base: Design | None = None) -> DesignSpace:
    """The paper's ranges as real intervals."""
    return DesignSpace(tuple(Gene(n, lv[0], lv[-1]) for n, lv in PAPER_LEVELS.items()),
                       _paper_base(base, "continuous"), "continuous")


def read_axis(name: str, spec, where: str) -> tuple[float, float, tuple[float, ...] | None]:
    """(low, high, levels or None) from a TOML table: levels = [...] or low/high (+ n). The one reader
    of an axis table: design spaces (optimize --space) and sweep files both use it."""
    if not isinstance(spec, dict):
        raise InputError(f"{where}: [{name}] must be a table with levels, or low and high")
    unknown = sorted(set(spec) - {"levels", "low", "high", "n"})
    if unknown:
        raise InputError(f"{where}: [{name}] has unknown key(s) {unknown}; use levels, or low, high and n")

    def num(v, what):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{where}: [{name}] {what} must be a finite number, got {v!r}")
        return float(v)

    if "levels" in spec:
        if set(spec) != {"levels"} or not isinstance(spec["levels"], list):
            raise InputError(f"{where}: [{name}] gives either levels = [...] or low/high/n, not both")
        lv = tuple(num(v, "levels") for v in spec["levels"])
        if len(lv) < 2 or any(b <= a for a, b in zip(lv, lv[1:])):
            raise InputError(f"{where}: [{name}] levels must be 2 or more increasing numbers")
        return lv[0], lv[-1], lv
    if "low" not in spec or "high" not in spec:
        raise InputError(f"{where}: [{name}] needs levels = [...], or low and high")
    low, high = num(spec["low"], "low"), num(spec["high"], "high")
    if not low < high:
        raise InputError(f"{where}: [{name}] needs low < high, got low={low} high={high}")
    if "n" in spec:
        n = spec["n"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise InputError(f"{where}: [{name}] n must be an integer >= 2, got {n!r}")
        return low, high, tuple(float(v) for v in np.linspace(low, high, n))
    return low, high, None



def from_toml(path: str | Path, base: Design | None = None) -> DesignSpace:
    """A space from TOML: one table per gene with `levels = [...]` or `low`/`high` (optionally `n`
    for evenly spaced levels). Genes not listed stay at the base design's value.

        [k]
        low = 5000
        high = 7500
        [c]
        levels = [150, 250, 400]
    """
    from twin.core.design import PRESETS

    base = base or PRESETS["paper"]
    p = Path(path)
    data = read_toml(p, "design-space file")
    genes = []
    for name in base.names:
        if name not in data:
            continue
        low, high, levels = read_axis(name, data[name], repr(str(p)))
        genes.append(Gene(name, low, high, levels))
    unknown = sorted(set(data) - set(base.names))
    if unknown:
        raise InputError(f"{str(p)!r}: unknown design variable(s) {unknown}; the model's are {', '.join(base.names)}")
    if not genes:
        raise InputError(f"{str(p)!r} declares no design variable")
    return DesignSpace(tuple(genes), base, p.stem)


def resolve(name_or_path: str, base: Design | None = None) -> DesignSpace:
    if name_or_path == "paper":
        return paper(base)
    if name_or_path == "continuous":
        return continuous(base)
    if not Path(name_or_path).exists():
        raise InputError(f"`space` {name_or_path!r} is neither paper, continuous nor an existing TOML file")
    return from_toml(name_or_path, base)
