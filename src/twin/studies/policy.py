"""The spin cycle's decision: which top speed a controller picks for a load from its estimate and the
machine's safe-speed envelope, when it redistributes instead, and the laundry a redistribution deals.

A policy reads the envelope as a map of safe (unbalance, top speed) cells (twin.studies.envelope: a
run from rest to that top speed that neither breaks the stepping criteria, moves the cabinet on its
feet, nor takes the tub beyond its clearance). For an estimate m +- s it takes the unbalances from
m - k_sigma s up to m (1 + margin) + k_sigma s, widened outward to the grid's neighbours, and picks
the highest top speed safe for every grid unbalance in that span. Below min_rpm it redistributes
(the laundry falls anew: Laundry.draw) and measures again, up to `tries` times, then spins at the
highest safe speed it has, or not at all when no grid speed is safe (a washer's unbalance error).
The oracle is the same rule read with the true unbalance and no margin; the fixed policy spins
every load at one speed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.space import DesignSpace, Gene

KINDS = ("estimate", "oracle", "fixed")


@dataclasses.dataclass(frozen=True)
class Load:
    """An unbalance in the drum: mass (kg, at the machine's drum radius), angle at t = 0 (rad, from +x
    towards +z) and axial offset (m, towards the rear; 3D models)."""

    mass_kg: float
    angle_rad: float = 0.0
    offset_m: float = 0.0


@dataclasses.dataclass(frozen=True)
class Laundry:
    """How a load's unbalance falls, at first and after each redistribution (an assumption, stated as
    such: no source gives the distribution): mass uniform in [min_kg, max_kg], angle uniform over the
    turn, axial offset uniform in [-offset_m, offset_m] (0 on the planar models)."""

    min_kg: float = 0.1
    max_kg: float = 2.0
    offset_m: float = 0.0

    def __post_init__(self):
        for name in ("min_kg", "max_kg", "offset_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"laundry {name} must be a finite number, got {v!r}")
        if not 0 < self.min_kg <= self.max_kg:
            raise InputError(f"laundry needs 0 < min_kg <= max_kg, got {self.min_kg:g} and {self.max_kg:g}")
        if self.offset_m < 0:
            raise InputError(f"laundry offset_m must be >= 0, got {self.offset_m:g}")

    def draw(self, rng: np.random.Generator) -> Load:
        mass = float(rng.uniform(self.min_kg, self.max_kg))
        angle = float(rng.uniform(0.0, 2 * math.pi))
        offset = float(rng.uniform(-self.offset_m, self.offset_m)) if self.offset_m > 0 else 0.0
        return Load(mass, angle, offset)

    def population(self, n: int, seed: int) -> list[Load]:
        """n loads as they first fall (load i from its own stream: seed, i, draw 0)."""
        return [self.draw(stream(seed, i)) for i in range(n)]


def stream(seed: int, load: int, draw: int = 0) -> np.random.Generator:
    """The random stream of a load's draw-th fall: the same for every policy, so that policies meet the
    same laundry when they redistribute as often."""
    return np.random.default_rng([int(seed), int(load), int(draw)])


@dataclasses.dataclass(frozen=True)
class SafeMap:
    """The envelope as the policy reads it: safe[i, j] for masses_kg[i] x rpms[j] (both increasing)."""

    masses_kg: tuple[float, ...]
    rpms: tuple[float, ...]
    safe: np.ndarray
    source: str = ""

    def __post_init__(self):
        safe = np.asarray(self.safe, bool)
        if safe.shape != (len(self.masses_kg), len(self.rpms)):
            raise InputError(f"safe map of shape {safe.shape} for {len(self.masses_kg)} masses x {len(self.rpms)} speeds")
        if np.any(np.diff(self.masses_kg) <= 0) or np.any(np.diff(self.rpms) <= 0):
            raise InputError("a safe map's masses and speeds must increase strictly")
        object.__setattr__(self, "safe", safe)

    @classmethod
    def of(cls, envelopes: Sequence, source: str = "", safe=None) -> "SafeMap":
        """The cells safe in every one of these envelopes (twin.studies.envelope.Envelope, one grid);
        safe(metrics, clearance_mm): whether a cell's run is safe (default: the envelope's own rule)."""
        first = envelopes[0]
        for e in envelopes[1:]:
            if e.masses_kg != first.masses_kg or e.rpms != first.rpms:
                raise InputError("envelopes combined into one safe map must share their grid")
        if safe is None:
            cells = [e.safe for e in envelopes]
        else:
            cells = [np.array([[safe(m, e.clearance_mm) for m in row] for row in e.metrics], bool) for e in envelopes]
        return cls(tuple(first.masses_kg), tuple(first.rpms), np.logical_and.reduce(cells), source)

    def top_rpm(self, low_kg: float, high_kg: float) -> float | None:
        """The highest grid speed safe for every grid unbalance from the largest at or below low_kg (the
        smallest, below the grid) to the smallest at or above high_kg; None when high_kg lies beyond
        the grid or no speed is safe for all of them."""
        m = np.asarray(self.masses_kg)
        if high_kg > m[-1] * (1 + 1e-12):
            return None
        lo = max(0, int(np.searchsorted(m, low_kg * (1 + 1e-12), side="right")) - 1)
        hi = int(np.searchsorted(m, high_kg * (1 - 1e-12), side="left"))
        ok = self.safe[lo:hi + 1].all(axis=0)
        return float(np.asarray(self.rpms)[ok].max()) if ok.any() else None


@dataclasses.dataclass(frozen=True)
class Policy:
    """A spin-cycle policy (see the module). kind: estimate (the drive's estimate), oracle (the true
    unbalance, margin and k_sigma ignored) or fixed (every load at fixed_rpm, no measurement).
    margin: the estimate read up by this fraction; k_sigma: and by this many standard deviations;
    min_rpm: a lower safe top speed is redistributed; tries: redistributions at most."""

    kind: str = "estimate"
    margin: float = 0.05
    k_sigma: float = 2.0
    min_rpm: float = 1000.0
    tries: int = 3
    fixed_rpm: float = 1000.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise InputError(f"policy kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        for name in ("margin", "k_sigma", "min_rpm", "fixed_rpm"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InputError(f"policy {name} must be a finite number >= 0, got {v!r}")
        if isinstance(self.tries, bool) or not isinstance(self.tries, int) or self.tries < 0:
            raise InputError(f"policy tries must be an integer >= 0, got {self.tries!r}")

    @property
    def measures(self) -> bool:
        return self.kind == "estimate"

    def span_kg(self, mass_kg: float, sigma_kg: float) -> tuple[float, float]:
        """The unbalances the policy must be safe for, given the estimate (or, for the oracle, the truth)."""
        if self.kind == "oracle":
            return mass_kg, mass_kg
        spread = self.k_sigma * sigma_kg
        return max(0.0, mass_kg - spread), mass_kg * (1 + self.margin) + spread

    def decide(self, safe: SafeMap | None, mass_kg: float, sigma_kg: float, tries_left: int) -> tuple[float, bool]:
        """(the top speed, 0 for none; whether to redistribute instead)."""
        if self.kind == "fixed":
            return self.fixed_rpm, False
        top = safe.top_rpm(*self.span_kg(mass_kg, sigma_kg))
        if (top is None or top < self.min_rpm) and tries_left > 0:
            return (top or 0.0), True
        return (top or 0.0), False

    def replace(self, **changes) -> "Policy":
        return dataclasses.replace(self, **changes)

    # -- the policy's parameters as design variables -----------------------------------------------------
    def as_design(self) -> Design:
        return Design.of(TUNABLE, [float(getattr(self, n)) for n in TUNABLE])

    @classmethod
    def from_design(cls, design: Design, base: "Policy | None" = None) -> "Policy":
        """The policy with a design's values of TUNABLE (tries rounded to a whole number)."""
        values = design.as_dict()
        unknown = sorted(set(values) - set(TUNABLE))
        if unknown:
            raise InputError(f"policy variables are {', '.join(TUNABLE)}; got {', '.join(unknown)}")
        if "tries" in values:
            values["tries"] = int(round(values["tries"]))
        return dataclasses.replace(base or cls(), **values)


TUNABLE = ("margin", "k_sigma", "min_rpm", "tries")
BOUNDS = {"margin": (0.0, 0.5), "k_sigma": (0.0, 4.0), "min_rpm": (400.0, 1400.0), "tries": (0.0, 6.0)}


def policy_space(base: Policy | None = None) -> DesignSpace:
    """The estimate-driven policy's parameters as a design space an optimiser can search (each within
    BOUNDS; tries is rounded), around base (default Policy())."""
    base = base or Policy()
    return DesignSpace(tuple(Gene(n, *BOUNDS[n]) for n in TUNABLE), base.as_design(), "policy")
