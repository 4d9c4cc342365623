"""The design variables a model declares in its MJCF, and how a design is written into the model.

    <text name="twin:variables" data="k_r k_l fric x_l zd"/>      the genes, in this order
    <text name="twin:var:k_r"  data="hanger_r.stiffness"/>         targets: ELEMENT.ATTR[*FACTOR]
    <text name="twin:var:fric" data="shock_r.frictionloss shock_l.frictionloss"/>
    <text name="twin:var:x_l"  data="hanger_l.anchor_x*-1"/>
    <numeric name="twin:levels:k_r" data="5000 6000 7000 8000"/>   discrete levels, and/or
    <numeric name="twin:bounds:fric" data="10 80"/>                a continuous range

A target sets the attribute to FACTOR x value. Attributes (ATTRIBUTES below): a tendon's
stiffness, damping, frictionloss, springlength; an element's anchor_x/y/z (the components of its
vector from the tub site to the cabinet anchor as drawn: setting one moves the anchor site); a
joint's stiffness, damping, frictionloss; a group body's mass; `control.NAME`, a semi-active law's
parameter (twin.model.control: it sets <numeric name="twin:control:NAME">). A variable's value in the model's
own design is read from the XML (all its targets must agree).

A model with no twin:var: declaration has the paper's six (docs/paper.md, the genetic algorithm) implied from its
springs and dampers: k and c shared equally by the elements of a side, and (xs, zs), (xd, zd) the
magnitudes of the element vectors, each element keeping its own signs.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from twin.core.design import PAPER_VARIABLES, UNITS, Design
from twin.model import control as control_mod

PREFIX = "twin:"
ANCHORS = {"anchor_x": 0, "anchor_y": 1, "anchor_z": 2}
# attribute -> (what it lives on, SI unit, constraint on the attribute value)
ATTRIBUTES = {
    "stiffness": ("tendon|joint", "N/m", ">=0"),
    "damping": ("tendon|joint", "N s/m", ">=0"),
    "frictionloss": ("tendon|joint", "N", ">=0"),
    "springlength": ("tendon", "m", ">0"),
    "anchor_x": ("element", "m", "any"),
    "anchor_y": ("element", "m", "any"),
    "anchor_z": ("element", "m", "any"),
    "mass": ("body", "kg", ">0"),
    "tilt": ("tub", "rad", "any"),
}
# A semi-active law's parameters (twin.model.control): targets `control.NAME` set twin:control:NAME.
CONTROL = "control"
ATTRIBUTES.update({name: (CONTROL, unit, rule) for name, (unit, rule) in control_mod.PARAMETERS.items()})
# The paper's six, implied when a model declares none: (element kind, attribute).
IMPLIED = {"k": ("spring", "stiffness"), "c": ("damper", "damping"), "xs": ("spring", "anchor_x"),
           "zs": ("spring", "anchor_z"), "xd": ("damper", "anchor_x"), "zd": ("damper", "anchor_z")}
REL_TOL = 1e-9  # targets "agree" within this (the XML holds decimal text of one value)


@dataclasses.dataclass(frozen=True)
class Target:
    """One attribute a variable drives: element.attr = factor * value."""

    element: str
    attr: str
    factor: float = 1.0
    kind: str = "tendon"  # tendon | joint | body | control | tilt

    @property
    def text(self) -> str:
        f = "" if self.factor == 1.0 else f"*{self.factor:g}"
        return f"{self.element}.{self.attr}{f}"


@dataclasses.dataclass(frozen=True)
class Variable:
    """A design variable: its targets, optional levels and bounds, and its unit."""

    name: str
    targets: tuple[Target, ...]
    levels: tuple[float, ...] | None = None
    bounds: tuple[float, float] | None = None
    unit: str = ""
    implied: bool = False  # one of the paper's six, implied (no twin:var: declaration)
    optional: bool = False  # implied without being listed: dropped (with a note) if the layout disagrees

    @property
    def attrs(self) -> set[str]:
        return {t.attr for t in self.targets}


def _num(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def parse_target(text: str) -> tuple[str, str, float] | str:
    """(element, attr, factor) from 'ELEMENT.ATTR' or 'ELEMENT.ATTR*FACTOR', or a problem text."""
    body, _, factor_text = text.partition("*")
    factor = 1.0
    if factor_text:
        f = _num(factor_text)
        if f is None or f == 0:
            return f"target {text!r}: factor must be a finite non-zero number"
        factor = f
    element, dot, attr = body.rpartition(".")
    if not dot or not element or not attr:
        return f"target {text!r} must be ELEMENT.ATTR or ELEMENT.ATTR*FACTOR"
    if attr not in ATTRIBUTES:
        return f"target {text!r}: unknown attribute {attr!r} (expected one of {', '.join(ATTRIBUTES)})"
    return element, attr, factor


def _unit(attr: str, kind: str, joint_type: int | None) -> str:
    unit = ATTRIBUTES[attr][1]
    if kind == "joint" and joint_type == int(mujoco.mjtJoint.mjJNT_HINGE):
        unit = {"N/m": "N m/rad", "N s/m": "N m s/rad", "N": "N m"}[unit]
    return unit


def declared(spec: mujoco.MjSpec, elements, group_bodies: set[str], fixed_bodies: set[str],
             joint_types: dict[str, int], tub: str | None = None,
             tub_free: bool = False) -> tuple[tuple[Variable, ...], list[str], list[str]]:
    """The model's variables from its <custom> declarations; (variables, problems, notes).

    elements: the contract's Element tuple (tub site -> cabinet site tendons); group_bodies: the
    bodies that move with the tub; fixed_bodies: group bodies whose mass the machine sets (tub,
    unbalance); joint_types: joint name -> mjtJoint; legacy_names: the variable list of a model
    that declares no twin:var: (None: the paper's six, dropping those the layout cannot imply).
    """
    problems: list[str] = []
    notes: list[str] = []
    text = spec.text(PREFIX + "variables")
    listed = text.data.split() if text is not None else None
    var_texts = {t.name[len(PREFIX) + 4:]: t.data for t in spec.texts if t.name.startswith(PREFIX + "var:")}
    if listed is not None and len(set(listed)) != len(listed):
        problems.append(f"twin:variables lists a name twice: {' '.join(listed)}")
    if not var_texts:
        return _implied(elements, listed, problems, notes)
    if listed is None:
        problems.append("twin:var: declarations need <text name=\"twin:variables\" data=\"...\"/> to give the "
                        f"genes' order (declared: {', '.join(var_texts)})")
        listed = list(var_texts)
    for name in var_texts:
        if name not in listed:
            problems.append(f"twin:var:{name} is declared but {name!r} is not in twin:variables")
    element_names = {e.name for e in elements}
    tendons = {t.name for t in spec.tendons}
    joints = set(joint_types)
    bodies = {b.name for b in spec.bodies}
    seen: dict[tuple[str, str], str] = {}
    out = []
    for name in listed:
        if name not in var_texts:
            if name in PAPER_VARIABLES:
                problems.append(f"variable {name!r} has no twin:var:{name} targets (the paper's six are only implied "
                                "when a model declares no twin:var: at all)")
            else:
                problems.append(f"variable {name!r} has no twin:var:{name} targets")
            continue
        items = var_texts[name].split()
        if not items:
            problems.append(f"twin:var:{name} lists no targets")
            continue
        targets = []
        for item in items:
            parsed = parse_target(item)
            if isinstance(parsed, str):
                problems.append(f"twin:var:{name}: {parsed}")
                continue
            element, attr, factor = parsed
            where = ATTRIBUTES[attr][0]
            kind = None
            if where == CONTROL or element == CONTROL:
                if element != CONTROL or where != CONTROL:
                    problems.append(f"twin:var:{name}: {item!r}: a law parameter is written control.NAME "
                                    f"(NAME one of {', '.join(control_mod.PARAMETERS)})")
                elif spec.numeric(control_mod.PREFIX + attr) is None:
                    problems.append(f"twin:var:{name}: {item!r}: the model declares no "
                                    f"<numeric name=\"{control_mod.PREFIX}{attr}\"/> for the variable to drive")
                else:
                    kind = CONTROL
            elif where == "element":
                if element in element_names:
                    kind = "tendon"
                else:
                    problems.append(f"twin:var:{name}: {item!r}: no element {element!r} (anchors belong to tendons "
                                    f"from a tub site to a cabinet site; found: {', '.join(sorted(element_names)) or 'none'})")
            elif where == "tub":
                if element != tub:
                    problems.append(f"twin:var:{name}: {item!r}: a tilt belongs to the tub body {tub!r}, not {element!r}")
                elif not tub_free:
                    problems.append(f"twin:var:{name}: {item!r}: a tilt turns a tub on a free joint (slide axes would "
                                    "turn with it)")
                else:
                    kind = "tilt"
            elif where == "body":
                if element not in bodies:
                    problems.append(f"twin:var:{name}: {item!r}: no body {element!r} (found: "
                                    f"{', '.join(sorted(b for b in bodies if b and b != 'world'))})")
                elif element not in group_bodies:
                    problems.append(f"twin:var:{name}: {item!r}: body {element!r} does not move with the tub (a mass "
                                    "variable belongs to a body of the oscillation group)")
                elif element in fixed_bodies:
                    problems.append(f"twin:var:{name}: {item!r}: the mass of {element!r} is a machine parameter "
                                    "(group_mass_kg / unbalance_mass_kg), not a design variable")
                elif not spec.body(element).explicitinertial:
                    problems.append(f"twin:var:{name}: {item!r}: body {element!r} needs an <inertial> element for "
                                    "its mass to be set")
                else:
                    kind = "body"
            else:
                in_t, in_j = element in tendons, element in joints
                if in_t and in_j:
                    problems.append(f"twin:var:{name}: {item!r}: {element!r} names both a tendon and a joint")
                elif in_t:
                    kind = "tendon"
                elif in_j and "joint" in where:
                    kind = "joint"
                else:
                    found = sorted(tendons | (joints if "joint" in where else set()))
                    what = "tendon or joint" if "joint" in where else "tendon"
                    problems.append(f"twin:var:{name}: {item!r}: no {what} {element!r} (found: "
                                    f"{', '.join(found) or 'none'})")
            if kind is None:
                continue
            key = (element, attr)
            if key in seen:
                problems.append(f"target {element}.{attr} is driven twice ({seen[key]} and {name})")
                continue
            seen[key] = name
            targets.append(Target(element, attr, factor, kind))
        if targets:
            units = {_unit(t.attr, t.kind, joint_types.get(t.element)) for t in targets}
            unit = units.pop() if len(units) == 1 else ""
            out.append(Variable(name, tuple(targets), unit=unit))
    return tuple(out), problems, notes


def _implied(elements, listed, problems: list[str], notes: list[str]):
    """The paper's six from the springs and dampers (a model without twin:var: declarations)."""
    names = list(listed) if listed is not None else list(PAPER_VARIABLES)
    out = []
    for name in names:
        if name not in IMPLIED:
            problems.append(f"declared variable {name!r} is not one of {', '.join(PAPER_VARIABLES)} and has no "
                            f"twin:var:{name} targets")
            continue
        kind, attr = IMPLIED[name]
        group = [e for e in elements if e.kind == kind]
        if not group:
            problems.append(f"variable {name!r} needs at least one {kind}")
            continue
        if attr in ("stiffness", "damping"):
            targets = tuple(Target(e.name, attr, e.share) for e in group)
        else:
            targets = tuple(Target(e.name, attr, e.sign_x if attr == "anchor_x" else e.sign_z) for e in group)
        out.append(Variable(name, targets, unit=UNITS[name], implied=True, optional=listed is None))
    return tuple(out), problems, notes


def check_declarations(spec: mujoco.MjSpec) -> list[str]:
    """Problems with the <custom> declarations' own form (before the model is compiled)."""
    problems: list[str] = []
    text = spec.text(PREFIX + "variables")
    var_texts = {t.name[len(PREFIX) + 4:]: t.data for t in spec.texts if t.name.startswith(PREFIX + "var:")}
    listed = text.data.split() if text is not None else (list(var_texts) if var_texts else list(PAPER_VARIABLES))
    for name in listed:
        if not var_texts and name not in IMPLIED:
            problems.append(f"declared variable {name!r} is not one of {', '.join(PAPER_VARIABLES)} and has no "
                            f"twin:var:{name} targets")
    for name, data in var_texts.items():
        for item in data.split():
            parsed = parse_target(item)
            if isinstance(parsed, str):
                problems.append(f"twin:var:{name}: {parsed}")
    add_ranges(spec, tuple(Variable(n, ()) for n in listed), problems)
    return problems


def add_ranges(spec: mujoco.MjSpec, variables: tuple[Variable, ...], problems: list[str]) -> tuple[Variable, ...]:
    """Attach twin:levels:VAR / twin:bounds:VAR to the variables, checking them."""
    by_name = {v.name: v for v in variables}
    levels, bounds = {}, {}
    for n in spec.numerics:
        if not n.name.startswith(PREFIX) or n.name == PREFIX + "gravity" or n.name.startswith(control_mod.PREFIX):
            continue
        parts = n.name[len(PREFIX):].split(":")
        if len(parts) != 2 or parts[0] not in ("levels", "bounds"):
            problems.append(f"unknown declaration {n.name!r} (expected twin:levels:VAR or twin:bounds:VAR)")
            continue
        kind, var = parts
        data = [float(x) for x in n.data]
        if var not in by_name:
            problems.append(f"{n.name!r} declares {kind} for {var!r}, which is not a declared variable")
        elif not all(math.isfinite(x) for x in data):
            problems.append(f"{n.name!r}: values must be finite, got {data}")
        elif kind == "levels" and (len(data) < 2 or np.any(np.diff(data) <= 0)):
            problems.append(f"{n.name!r}: levels must be two or more increasing numbers, got {data}")
        elif kind == "bounds" and (len(data) != 2 or not data[0] < data[1]):
            problems.append(f"{n.name!r}: bounds must be two numbers low < high, got {data}")
        else:
            (levels if kind == "levels" else bounds)[var] = tuple(data)
    out = []
    for v in variables:
        lv, bd = levels.get(v.name), bounds.get(v.name)
        if lv is not None and bd is not None and (lv[0] < bd[0] or lv[-1] > bd[1]):
            problems.append(f"variable {v.name!r}: levels {lv[0]:g} .. {lv[-1]:g} lie outside its bounds "
                            f"{bd[0]:g} .. {bd[1]:g}")
        for value in (lv or ()) + (bd or ()):
            bad = check_value(v, value)
            if bad:
                problems.append(f"variable {v.name!r}: declared {'level' if lv and value in lv else 'bound'} "
                                f"{value:g} {bad}")
                break
        out.append(dataclasses.replace(v, levels=lv, bounds=bd))
    return tuple(out)


def check_value(v: Variable, value: float) -> str | None:
    """Why value is not physical for v's targets (e.g. a negative stiffness), or None."""
    for t in v.targets:
        rule = ATTRIBUTES[t.attr][2]
        x = t.factor * value
        if rule == ">=0" and x < 0:
            return f"makes {t.element}.{t.attr} negative ({x:g})"
        if rule == ">0" and not x > 0:
            return f"makes {t.element}.{t.attr} {x:g} (it must be > 0)"
    return None


# -- reading the model's own values and writing a design ---------------------------------------------------
def attribute(spec: mujoco.MjSpec, t: Target, vectors: dict[str, np.ndarray], tilt: float | None = 0.0) -> float:
    """The value of a target's attribute in the spec (anchors from the drawn element vectors; tilt:
    the tub's drawn tilt about x, None where it is not a rotation about x alone)."""
    if t.attr == "tilt":
        return math.nan if tilt is None else tilt
    if t.attr in ANCHORS:
        return float(vectors[t.element][ANCHORS[t.attr]])
    if t.kind == "body":
        return float(spec.body(t.element).mass)
    if t.kind == CONTROL:
        return float(spec.numeric(control_mod.PREFIX + t.attr).data[0])
    obj = spec.tendon(t.element) if t.kind == "tendon" else spec.joint(t.element)
    value = getattr(obj, t.attr)
    return float(value) if np.ndim(value) == 0 else float(np.asarray(value)[0])


def read_values(spec: mujoco.MjSpec, variables: tuple[Variable, ...], vectors: dict[str, np.ndarray],
                exact: dict[str, float] | None = None, tilt: float | None = 0.0) -> tuple[Design, list[str]]:
    """The model's own design, read through each variable's targets; (design, problems).

    exact: values the XML was laid out from (its `design` numeric); each is used where it agrees
    with the XML, since a site position minus a tub position is off in the last bits.
    """
    problems, values = [], {}
    for v in variables:
        implied = [(t, attribute(spec, t, vectors, tilt) / t.factor) for t in v.targets]
        first = implied[0][1]
        if not math.isfinite(first):
            problems.append(f"variable {v.name!r}: the tub is drawn turned about more than the x axis; a tilt "
                            "variable needs the tub drawn upright or tilted about x only")
            continue
        if any(not math.isclose(x, first, rel_tol=REL_TOL, abs_tol=1e-12) for _, x in implied):
            listing = ", ".join(f"{t.text} gives {x:.6g}" for t, x in implied)
            problems.append(f"variable {v.name!r}: its targets disagree in the XML ({listing})")
            continue
        if exact and v.name in exact and math.isclose(exact[v.name], first, rel_tol=REL_TOL, abs_tol=1e-12):
            first = exact[v.name]
        values[v.name] = first
    return Design(values), problems


def assignments(variables: tuple[Variable, ...], design: Design,
                vectors: dict[str, np.ndarray]) -> tuple[list[tuple[Target, float]], dict[str, np.ndarray]]:
    """What a design sets: (target, value) for every attribute but the anchors, and each element's
    vector as it now runs (anchors moved; the caller places the anchor sites, it knows the frames)."""
    out = {name: v.copy() for name, v in vectors.items()}
    pairs = []
    for v in variables:
        value = design[v.name]
        for t in v.targets:
            x = value * t.factor
            if t.attr in ANCHORS:
                out[t.element][ANCHORS[t.attr]] = x
            else:
                pairs.append((t, x))
    return pairs, out


def set_attribute(spec: mujoco.MjSpec, kind: str, element: str, attr: str, x: float) -> None:
    """One tendon's or joint's attribute in a spec (a body's mass is set by the caller)."""
    if attr in ("stiffness", "damping"):
        obj = spec.tendon(element) if kind == "tendon" else spec.joint(element)
        getattr(obj, attr)[0] = x
    elif attr == "springlength":
        spec.tendon(element).springlength = [x, x]
    else:
        obj = spec.tendon(element) if kind == "tendon" else spec.joint(element)
        obj.frictionloss = x
