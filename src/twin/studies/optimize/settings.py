"""How an optimisation runs: method, mode, the GA's and DE's knobs and the stopping rules, checked once."""

from __future__ import annotations

import dataclasses

from twin.core.errors import InputError
from twin.core.metrics import FITNESS

# Objectives for the multi-objective run (all maximised, as PyGAD's NSGA-II does).
OBJECTIVES = {
    "transient": ("1/Span_tr", lambda m: 1.0 / m.span_tr_m),
    "steady": ("1/Span_st", lambda m: 1.0 / m.span_st_m),
    "radial": ("1/radial_max", lambda m: 1e3 / m.radial_max_mm),
}
METHODS = ("ga", "de")
MODES = ("default", "paper")
SELECTIONS = ("rws", "sus", "sss", "rank", "tournament", "random")
CROSSOVERS = ("single_point", "two_points", "uniform", "scattered", "sbx")  # sbx: simulated binary, PyGAD 3.9
MUTATIONS = ("random", "swap", "inversion", "scramble", "polynomial")
DE_STRATEGIES = ("best1bin", "best1exp", "rand1bin", "rand1exp", "rand2bin", "rand2exp", "best2bin", "best2exp",
                 "currenttobest1bin", "currenttobest1exp", "randtobest1bin", "randtobest1exp")
# The paper's GA (docs/paper.md#the-genetic-algorithm-and-the-gene-levels) where it speaks, a classic simple GA where it is silent.
PAPER_GA = dict(selection="rws", crossover="single_point", crossover_probability=0.85, mutation="random",
                mutation_probability=0.05, elitism=0)
PAPER_STOP = dict(stall_tolerance=0.01, stall_generations=5)
# Chosen by measurement against exhaustive truth: scripts/optimizer_benchmark.py, docs/optimisation.md "Choosing the
# optimiser". Elitism: "half" keeps the best half of a population (population // 2, at least 1), so that each
# generation breeds `population` children from the best of parents and children together.
DEFAULT_GA = dict(selection="tournament", crossover="sbx", crossover_probability=0.85, mutation="polynomial",
                  mutation_probability=1 / 6, elitism="half")
# The distribution indices of SBX and polynomial mutation (small: children spread widely around their parents;
# pymoo's documented integer setting uses 3 for both). They act only when those operators are chosen.
SBX_ETA = 3.0
PM_ETA = 3.0
DEFAULT_STOP = dict(patience=30)
# The default mode's search (single objective; NSGA-II takes fresh children only): every child a design not
# simulated before, and the best polished by a coordinate search once the GA has not improved it for
# polish_after generations. Chosen on scripts/optimizer_benchmark.py, docs/optimisation.md.
DEFAULT_SEARCH = dict(fresh=True, polish_after=1, polish_pairs=True, polish_restarts=True)
DEFAULT_DE = dict(de_strategy="best1bin", de_mutation=(0.5, 1.0), de_recombination=0.7)
GA_KNOBS = tuple(PAPER_GA)
DE_KNOBS = tuple(DEFAULT_DE)
SEARCH_KNOBS = tuple(DEFAULT_SEARCH)


@dataclasses.dataclass(frozen=True)
class GASettings:
    """Optimiser knobs. A knob left None takes the value of the method and mode (DEFAULT_GA, PAPER_GA,
    DEFAULT_STOP, PAPER_STOP, DEFAULT_DE); a knob that does not apply to them stays None, and giving
    one is an error (nothing is silently ignored).

    generations: default mode (GA and DE): the number of populations evaluated, the initial one
    included, at most; paper mode: the cap of the second stage, so generations + 1 populations.
    patience (default mode): stop when the best design has not improved for this many
    generations (0: never, run to the cap). stall_tolerance / stall_generations (paper mode): the
    first stage, relative change of the total fitness a generation for that many generations.
    de_mutation: DE's differential weight F, a number or (low, high) for dithering per generation;
    de_recombination: its crossover probability CR.
    fresh (default-mode GA and NSGA-II): every generation simulates `population` designs not
    simulated before (a child that repeats one is mutated until it is new; the elite rides on top),
    so the run's budget is population x generations simulations, counted. polish_after (default-mode
    GA, one fitness): once the best design has not improved for this many generations, a coordinate
    search over its neighbours (the next level of each gene on a grid, a halving step on a range),
    in batches, inside the same budget (0: no polish). polish_pairs: on a grid, once no one-gene move
    beats the best, try every two-gene move once before the polish ends. polish_restarts: once the best
    is polished to its end, later polishes climb from the best design no polish has looked at.
    elitism left None in the default mode: half the population (population // 2, at least 1).
    """

    fitness: str = "f3"
    population: int = 50
    generations: int = 100
    seed: int = 0
    method: str = "ga"
    mode: str = "default"
    selection: str | None = None
    crossover: str | None = None
    crossover_probability: float | None = None
    mutation: str | None = None
    mutation_probability: float | None = None  # per gene
    elitism: int | None = None
    patience: int | None = None
    stall_tolerance: float | None = None  # a: relative change of the total fitness of a generation
    stall_generations: int | None = None
    de_strategy: str | None = None
    de_mutation: float | tuple[float, float] | None = None
    de_recombination: float | None = None
    objectives: tuple[str, ...] = ()  # non-empty: NSGA-II over these instead of `fitness`
    fresh: bool | None = None
    polish_after: int | None = None
    polish_pairs: bool | None = None
    polish_restarts: bool | None = None

    def __post_init__(self):
        if self.method not in METHODS:
            raise InputError(f"unknown method {self.method!r}; expected one of {', '.join(METHODS)}")
        if self.mode not in MODES:
            raise InputError(f"unknown mode {self.mode!r}; expected one of {', '.join(MODES)}")
        if self.objectives:
            bad = [o for o in self.objectives if o not in OBJECTIVES]
            if bad or len(self.objectives) < 2:
                raise InputError(f"`objectives` needs two or more of {', '.join(OBJECTIVES)}, got "
                                 f"{','.join(self.objectives)}")
            if self.method != "ga":
                raise InputError("`objectives` (NSGA-II) is a GA run; `method='de'` optimises one fitness")
        elif self.fitness not in FITNESS:
            raise InputError(f"unknown fitness {self.fitness!r}; expected one of {', '.join(FITNESS)}")
        if self.method == "de" and self.mode == "paper":
            raise InputError("`mode='paper'` is the paper's GA; it does not apply to `method='de'`")
        self._fill()
        if self.population < (5 if self.method == "de" else 2):
            raise InputError(f"`population` must be >= {5 if self.method == 'de' else 2}"
                             f"{' for `method=' + repr(self.method) + '`' if self.method == 'de' else ''}, "
                             f"got {self.population}")
        if self.generations < 1:
            raise InputError(f"`generations` must be >= 1, got {self.generations}")
        self._check_ga() if self.method == "ga" else self._check_de()
        if self.patience is not None and self.patience < 0:
            raise InputError(f"`patience` must be >= 0, got {self.patience}")
        if self.polish_after is not None and (isinstance(self.polish_after, bool) or self.polish_after < 0):
            raise InputError(f"`polish_after` must be >= 0, got {self.polish_after}")
        if self.stall_tolerance is not None and (not self.stall_tolerance >= 0 or self.stall_generations < 1):
            raise InputError("stall tolerance must be >= 0 and stall generations >= 1")

    def _fill(self) -> None:
        """Knobs left None from the method and mode; knobs given that do not apply are refused."""
        preset = dict(PAPER_GA if self.mode == "paper" else DEFAULT_GA) if self.method == "ga" else dict(DEFAULT_DE)
        if self.objectives:
            preset.pop("selection")  # NSGA-II selects by non-dominated sorting
        elif self.mode == "paper":
            preset |= PAPER_STOP
        else:
            preset |= DEFAULT_STOP
        if self.method == "ga" and self.mode == "default":
            preset |= {"fresh": DEFAULT_SEARCH["fresh"]} | ({} if self.objectives else
                                                             {k: DEFAULT_SEARCH[k] for k in ("polish_after",
                                                                                             "polish_pairs",
                                                                                             "polish_restarts")})
        given = [k for k in (*GA_KNOBS, *DE_KNOBS, *PAPER_STOP, *DEFAULT_STOP, *SEARCH_KNOBS)
                 if k not in preset and getattr(self, k) is not None]
        if given:
            what = f"`method={self.method!r}`" + (f" `mode={self.mode!r}`" if self.method == "ga" else "")
            what += " with `objectives` (NSGA-II)" if self.objectives else ""
            raise InputError(f"{', '.join(f'`{k}`' for k in given)} does not apply to {what}")
        for k, v in preset.items():
            if getattr(self, k) is None:
                object.__setattr__(self, k, max(1, self.population // 2) if v == "half" else v)

    def _check_ga(self) -> None:
        choices = [("crossover", CROSSOVERS), ("mutation", MUTATIONS)]
        if not self.objectives:
            choices.insert(0, ("selection", SELECTIONS))
        for name, options in choices:
            if getattr(self, name) not in options:
                raise InputError(f"unknown {name} {getattr(self, name)!r}; expected one of {', '.join(options)}")
        for name in ("crossover_probability", "mutation_probability"):
            if not 0 <= getattr(self, name) <= 1:
                raise InputError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0 <= self.elitism < self.population:
            raise InputError(f"`elitism` must be in [0, population), got {self.elitism}")

    def _check_de(self) -> None:
        if self.de_strategy not in DE_STRATEGIES:
            raise InputError(f"unknown DE strategy {self.de_strategy!r}; expected one of {', '.join(DE_STRATEGIES)}")
        f = self.de_mutation
        f = tuple(float(v) for v in f) if isinstance(f, (tuple, list)) else (float(f),)
        if len(f) not in (1, 2) or not all(0 <= v <= 2 for v in f) or (len(f) == 2 and f[0] > f[1]):
            raise InputError(f"`de_mutation` must be F or LOW:HIGH with 0 <= LOW <= HIGH <= 2, got {self.de_mutation}")
        object.__setattr__(self, "de_mutation", f if len(f) == 2 else f[0])
        if not 0 <= self.de_recombination <= 1:
            raise InputError(f"`de_recombination` must be in [0, 1], got {self.de_recombination}")

    @property
    def multi_objective(self) -> bool:
        return bool(self.objectives)

    @property
    def paper(self) -> bool:
        return self.mode == "paper"

    @property
    def last_generation(self) -> int:
        """Index of the last generation a run may reach (generation 0 is the initial population)."""
        return self.generations if self.paper else self.generations - 1

    @property
    def budget(self) -> int | None:
        """Simulations a run with fresh children may spend (population x generations); None otherwise."""
        return self.population * self.generations if self.fresh else None

    @property
    def generations_meaning(self) -> str:
        if self.paper:
            return (f"paper mode: the cap of the second stage; up to {self.generations + 1} populations are "
                    f"evaluated, the initial one included")
        if self.fresh:
            return (f"a budget of {self.budget} simulations ({self.population} x {self.generations}): up to "
                    f"{self.generations} populations, the initial one included, each of {self.population} designs "
                    f"not simulated before" + (", the polish of the best design inside the same budget"
                                               if self.polish_after else ""))
        return f"up to {self.generations} populations are evaluated, the initial one included"

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)
