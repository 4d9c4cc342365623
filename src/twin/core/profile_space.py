"""Spin-profile genes: the ramp time constant, a plateau and the top speed as design levers.

A design space may carry genes that are not model variables. Profile genes are named
`profile.NAME` (NAME: tau_s, plateau_rpm, plateau_s, rpm). `extend` adds them to a DesignSpace
(its base design gains the profile entries) and `split` cuts a design the GA proposes into the
model's Design and the SpinProfile it drives, so a TwinModel never sees them.
"""

from __future__ import annotations

import dataclasses
import math

from twin.core.design import Design
from twin.core.errors import InputError, parse_number
from twin.core.metrics import Windows
from twin.core.profiles import SpinProfile
from twin.core.space import DesignSpace, Gene

PREFIX = "profile."
GENES = ("tau_s", "plateau_rpm", "plateau_s", "rpm")
ALIASES = {"tau": "tau_s"}
UNITS = {"tau_s": "s", "plateau_rpm": "rpm", "plateau_s": "s", "rpm": "rpm"}
# What each gene may be at all (low, high; plateau_s also below the run's duration).
LIMITS = {"tau_s": (0.05, 10.0), "plateau_rpm": (0.0, 2000.0), "plateau_s": (0.0, math.inf), "rpm": (1.0, 2000.0)}
# Bounds a gene named without LOW:HIGH gets.
DEFAULT_BOUNDS = {"tau_s": (0.8, 3.0), "plateau_rpm": (100.0, 400.0), "plateau_s": (0.0, 5.0), "rpm": (600.0, 1200.0)}


def is_profile(name: str) -> bool:
    return name.startswith(PREFIX)


def parse_genes(text: str, duration_s: float) -> tuple[Gene, ...]:
    """Genes from 'tau_s,plateau_rpm=100:400,rpm=800:1200' (a name alone takes DEFAULT_BOUNDS)."""
    genes = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        name, _, bounds = (s.strip() for s in item.partition("="))
        name = ALIASES.get(name, name)
        if name not in GENES:
            raise InputError(f"unknown profile gene {name!r}; expected one of {', '.join(GENES)}")
        if bounds:
            lo_text, sep, hi_text = bounds.partition(":")
            if not sep:
                raise InputError(f"profile gene {name}: bounds must be LOW:HIGH, got {bounds!r}")
            low = parse_number(lo_text, f"profile gene {name} low")
            high = parse_number(hi_text, f"profile gene {name} high")
        else:
            low, high = DEFAULT_BOUNDS[name]
        genes.append(gene(name, low, high, duration_s))
    if not genes:
        raise InputError("`profile_genes` names no gene")
    names = [g.name for g in genes]
    if len(set(names)) != len(names):
        raise InputError(f"a profile gene is named twice: {', '.join(n[len(PREFIX):] for n in names)}")
    return tuple(genes)


def gene(name: str, low: float, high: float, duration_s: float) -> Gene:
    """One profile gene, its bounds checked against what the variable may be."""
    lo_ok, hi_ok = LIMITS[name]
    if name == "plateau_s":
        hi_ok = duration_s
    if low < lo_ok or high > hi_ok or (name == "plateau_s" and high >= duration_s):
        allowed = (f"[0, {duration_s:g}) s, before the end of the run" if name == "plateau_s"
                   else f"[{lo_ok:g}, {hi_ok:g}] {UNITS[name]}")
        raise InputError(f"profile gene {name}: bounds {low:g}:{high:g} {UNITS[name]} must lie in {allowed}")
    if not low < high:
        raise InputError(f"profile gene {name}: bounds need LOW < HIGH, got {low:g}:{high:g}")
    return Gene(PREFIX + name, float(low), float(high))


def _base_value(profile: SpinProfile, name: str, g: Gene) -> float:
    v = getattr(profile, name)
    return g.low if v is None else float(v)


def check(genes: tuple[Gene, ...], profile: SpinProfile, case_rpms: tuple[float, ...] = (),
          case_fields: tuple[str, ...] = ()) -> None:
    """InputError unless the genes make valid profiles with this base (and these load cases' rpm)."""
    if profile.kind == "table":
        raise InputError("profile genes shape a ramp or updown profile, not a table (CSV) profile")
    bounds = {g.name[len(PREFIX):]: (g.low, g.high) for g in genes}
    clash = [f for f in case_fields if f in bounds]
    if clash:
        raise InputError(f"profile gene {clash[0]} and the load set's cases both set the profile's {clash[0]}; "
                         "drop one of them")
    if "plateau_s" in bounds and "plateau_rpm" not in bounds and profile.plateau_rpm is None:
        raise InputError("profile gene plateau_s needs a plateau speed: add plateau_rpm to the genes or give "
                         "`plateau_rpm`")
    if "plateau_rpm" in bounds and "plateau_s" not in bounds and not profile.plateau_s > 0:
        raise InputError("profile gene plateau_rpm has no effect without a plateau duration: add plateau_s to the "
                         "genes or give `plateau_s`")
    plateau_high = bounds.get("plateau_rpm", (None, profile.plateau_rpm))[1]
    if plateau_high is not None:
        top_low = min((bounds.get("rpm", (profile.rpm,))[0], *case_rpms))
        if plateau_high > top_low:
            raise InputError(f"the plateau speed may reach {plateau_high:g} rpm, above the lowest top speed "
                             f"({top_low:g} rpm): keep plateau_rpm's high bound at or below the top speed's")
    if profile.kind == "updown" and "plateau_s" in bounds and bounds["plateau_s"][1] >= profile.down_at_s:
        raise InputError(f"profile gene plateau_s reaches {bounds['plateau_s'][1]:g} s, not before the stop at "
                         f"{profile.down_at_s:g} s")


def check_windows(windows: Windows) -> None:
    """InputError unless the transient window runs up to the steady one: a proposed profile must be
    steady over the steady window (else it is dead), so then every instant of its spin-up is measured
    and no plateau can push the resonance passage out of the measures (e.g. past the paper's 5 s)."""
    if windows.transient[0] > 0 or windows.transient[1] < windows.steady[0]:
        raise InputError(f"profile genes need the transient window to cover the whole spin-up, from 0 s to the "
                         f"steady window's start ({windows.steady[0]:g} s), so no proposed profile can move its "
                         f"resonance passage out of the measures; give `transient=(0, {windows.steady[0]:g})`")


def extend(space: DesignSpace, genes: tuple[Gene, ...], profile: SpinProfile) -> DesignSpace:
    """The space with the profile genes added after the model's (base values from the profile)."""
    clash = [g.name for g in space.genes if is_profile(g.name)]
    if clash:
        raise InputError(f"the design space already has profile gene {clash[0]}")
    base = Design(space.base.as_dict() | {g.name: _base_value(profile, g.name[len(PREFIX):], g) for g in genes})
    return dataclasses.replace(space, genes=space.genes + tuple(genes), base=base,
                               name=f"{space.name}+profile")


def split(design: Design, profile: SpinProfile) -> tuple[Design, SpinProfile]:
    """(the model's design, the profile its profile.* entries make from the base profile)."""
    if not any(is_profile(n) for n in design.names):
        return design, profile
    changes = {n[len(PREFIX):]: v for n, v in design.items() if is_profile(n)}
    return model_design(design), profile.replace(**changes)


def model_design(design: Design) -> Design:
    """The design without its profile entries (what the MJCF is built from)."""
    return Design({n: v for n, v in design.items() if not is_profile(n)})
