"""A suspension design: values for the variables a model declares (twin.model.variables), SI units.

The paper's six (k, c, xs, zs, xd, zd; docs/paper.md) are one such set of variables; the
presets below are designs of them. Which values are physical (a stiffness >= 0, ...) depends on
what each variable drives, so the model checks a design (TwinModel.check_design), not this class.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from twin.core.errors import InputError

PAPER_VARIABLES = ("k", "c", "xs", "zs", "xd", "zd")
FIELDS = PAPER_VARIABLES  # the paper's design vector, in its order
UNITS = {"k": "N/m", "c": "N s/m", "xs": "m", "zs": "m", "xd": "m", "zd": "m"}


class Design(Mapping):
    """An immutable, ordered mapping of variable name -> value (float).

    Design(k=6155, c=308.6, ...) or Design({"k_r": 7000, ...}) or Design.of(names, values).
    Values are also attributes (design.k). Two designs are equal when they have the same names
    in the same order and bit-identical values; a design is hashable (a cache key).
    """

    __slots__ = ("_names", "_values")

    def __init__(self, values: Mapping | Iterable | None = None, /, **kw: float):
        items = list(dict(values).items()) if values is not None else []
        items += list(kw.items())
        names = tuple(str(k) for k, _ in items)
        if len(set(names)) != len(names):
            raise InputError(f"design gives a variable twice: {', '.join(names)}")
        vals = []
        for name, v in items:
            try:
                x = float(v) if not isinstance(v, (bool, str)) else math.nan
            except (TypeError, ValueError):
                x = math.nan
            if not math.isfinite(x):
                raise InputError(f"design {name} must be a finite number, got {v!r}")
            vals.append(x)
        object.__setattr__(self, "_names", names)
        object.__setattr__(self, "_values", tuple(vals))

    @classmethod
    def of(cls, names: Iterable[str], values: Iterable[float]) -> "Design":
        names, values = tuple(names), tuple(values)
        if len(names) != len(values):
            raise InputError(f"design needs {len(names)} values ({', '.join(names)}), got {len(values)}")
        return cls(zip(names, values))

    def __setattr__(self, name, value):
        raise AttributeError("Design is immutable; use design.replace(...)")

    def __getattr__(self, name: str) -> float:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._values[self._names.index(name)]
        except ValueError:
            raise AttributeError(f"design has no variable {name!r} (it has {', '.join(self._names)})") from None

    def __getitem__(self, name: str) -> float:
        try:
            return self._values[self._names.index(name)]
        except ValueError:
            raise KeyError(name) from None

    def __iter__(self):
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Design):
            return NotImplemented
        return self._names == other._names and self._values == other._values

    def __hash__(self) -> int:
        return hash((self._names, self._values))

    def __repr__(self) -> str:
        return "Design(" + ", ".join(f"{n}={v!r}" for n, v in zip(self._names, self._values)) + ")"

    def __reduce__(self):
        return (Design.of, (self._names, self._values))

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    def as_dict(self) -> dict[str, float]:
        return dict(zip(self._names, self._values))

    def as_tuple(self) -> tuple[float, ...]:
        return self._values

    @classmethod
    def from_dict(cls, d: Mapping) -> "Design":
        return cls(d)

    def replace(self, **changes: float) -> "Design":
        """A copy with some values changed; only variables the design has may change."""
        unknown = [k for k in changes if k not in self._names]
        if unknown:
            raise InputError(f"unknown design variable {unknown[0]!r}; expected one of {', '.join(self._names)}")
        return Design.of(self._names, (changes.get(n, v) for n, v in zip(self._names, self._values)))


# The paper's original design and its Table 5 (the GA's optima): docs/paper.md.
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
