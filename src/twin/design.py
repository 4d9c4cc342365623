"""Suspension design: the paper's six variables (PAPER.md section 3), SI units."""

from __future__ import annotations

import dataclasses
import math

from twin.errors import InputError

FIELDS = ("k", "c", "xs", "zs", "xd", "zd")
UNITS = {"k": "N/m", "c": "N s/m", "xs": "m", "zs": "m", "xd": "m", "zd": "m"}


@dataclasses.dataclass(frozen=True)
class Design:
    """Spring stiffness k, damping c and the element vectors (xs, zs), (xd, zd) at equilibrium.

    The block is symmetric: spring i runs from its tub attachment by (+-xs, +zs) to the cabinet
    top, damper i by (+-xd, -zd) to the cabinet base.
    """

    k: float  # N/m, each spring
    c: float  # N s/m, each damper
    xs: float  # m
    zs: float  # m
    xd: float  # m
    zd: float  # m

    def __post_init__(self):
        for name in FIELDS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"design {name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.k <= 0:
            raise InputError(f"design k (spring stiffness) must be > 0 N/m, got {self.k!r}")
        if self.c < 0:
            raise InputError(f"design c (damping) must be >= 0 N s/m, got {self.c!r}")
        for name in ("zs", "zd"):
            if getattr(self, name) <= 0:
                raise InputError(f"design {name} must be > 0 m, got {getattr(self, name)!r}")
        for name in ("xs", "xd"):
            if getattr(self, name) < 0:
                raise InputError(f"design {name} must be >= 0 m, got {getattr(self, name)!r}")

    def as_dict(self) -> dict[str, float]:
        return {f: getattr(self, f) for f in FIELDS}

    def as_tuple(self) -> tuple[float, ...]:
        return tuple(getattr(self, f) for f in FIELDS)

    @classmethod
    def from_dict(cls, d: dict) -> "Design":
        unknown = sorted(set(d) - set(FIELDS))
        missing = [f for f in FIELDS if f not in d]
        if unknown or missing:
            raise InputError(f"design needs keys {', '.join(FIELDS)}; unknown {unknown}, missing {missing}")
        return cls(**{f: d[f] for f in FIELDS})

    def replace(self, **changes: float) -> "Design":
        unknown = sorted(set(changes) - set(FIELDS))
        if unknown:
            raise InputError(f"unknown design variable {unknown[0]!r}; expected one of {', '.join(FIELDS)}")
        return dataclasses.replace(self, **changes)


# PAPER.md section 2 (original) and Table 5 (the paper's GA optima).
PRESETS: dict[str, Design] = {
    "paper": Design(k=6155.0, c=308.6, xs=0.075, zs=0.19, xd=0.075, zd=0.205),
    "paper-f1": Design(k=6071.4, c=400.0, xs=0.0871, zs=0.1513, xd=0.0871, zd=0.1153),
    "paper-f2": Design(k=7142.9, c=150.0, xs=0.0729, zs=0.2126, xd=0.0871, zd=0.1),
    "paper-f3": Design(k=5000.0, c=364.29, xs=0.0729, zs=0.1717, xd=0.0871, zd=0.1459),
}


def preset(name: str) -> Design:
    try:
        return PRESETS[name]
    except KeyError:
        raise InputError(f"unknown design preset {name!r}; expected one of {', '.join(PRESETS)}") from None
