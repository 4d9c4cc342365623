"""Semi-active dampers declared in the MJCF: which dampers are controlled, by which law, with what.

    <text name="twin:semiactive" data="damper1 damper2"/>   the controlled dampers
    <text name="twin:control" data="schedule"/>             the law (LAWS)
    <numeric name="twin:control:c_high" data="1200"/>       N s/m, the on state
    <numeric name="twin:control:tau_s" data="0.015"/>       s, the damper's response time
    <numeric name="twin:control:on_rpm" data="40"/>         law parameters (LAWS[law])
    <text name="twin:var:c_hi" data="control.c_high"/>     a law parameter as a design variable

A controlled damper's viscous coefficient is c(t) = c_low + (c_high - c_low) s(t), c_low its own
tendon damping (its off state), and its state s follows the command u in [0, 1] with
ds/dt = (u - s) / tau_s. twin builds this as one actuator per damper on the damper's tendon
(ACTUATOR_PREFIX + name): force -(c_high - c_low) x tendon velocity x activation, the activation
MuJoCo's first-order filter of the command. The law computes u: `schedule` from the profile's
commanded speed (known before the run), `amplitude` from the sensors during it (twin.sim.control).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco

PREFIX = "twin:control:"
ACTUATOR_PREFIX = "twin_semiactive_"
# law -> its parameters, each one required
LAWS = {
    "schedule": ("c_high", "tau_s", "on_rpm", "off_rpm"),
    "amplitude": ("c_high", "tau_s", "on_mm", "off_mm", "sample_hz", "delay_s"),
}
FEEDBACK = ("amplitude",)  # laws that need the run's sensors (stepped from Python)
# parameter -> (unit, rule on its value)
PARAMETERS = {
    "c_high": ("N s/m", ">=0"), "tau_s": ("s", ">0"), "on_rpm": ("rpm", ">=0"), "off_rpm": ("rpm", ">=0"),
    "on_mm": ("mm", ">=0"), "off_mm": ("mm", ">=0"), "sample_hz": ("Hz", ">0"), "delay_s": ("s", ">=0"),
}
# (low, high): the first must not exceed the second (the schedule's band; the hysteresis's order)
ORDERED = (("on_rpm", "off_rpm"), ("off_mm", "on_mm"))


@dataclasses.dataclass(frozen=True)
class Control:
    """A model's semi-active dampers, their law and its parameters as the XML gives them."""

    law: str
    dampers: tuple[str, ...]
    params: tuple[tuple[str, float], ...]

    @property
    def feedback(self) -> bool:
        return self.law in FEEDBACK

    @property
    def values(self) -> dict[str, float]:
        return dict(self.params)

    def actuator(self, damper: str) -> str:
        return ACTUATOR_PREFIX + damper

    @property
    def actuators(self) -> tuple[str, ...]:
        return tuple(self.actuator(d) for d in self.dampers)


def check_params(law: str, values: dict[str, float]) -> list[str]:
    """Problems with a law's parameter values (each physical, the ordered pairs in order)."""
    problems = []
    for name in LAWS[law]:
        x = values[name]
        rule = PARAMETERS[name][1]
        if not math.isfinite(x) or (rule == ">=0" and x < 0) or (rule == ">0" and not x > 0):
            problems.append(f"twin:control:{name} must be {'> 0' if rule == '>0' else '>= 0'}, got {x:g}")
    for lo, hi in ORDERED:
        if lo in values and hi in values and values[lo] > values[hi]:
            problems.append(f"twin:control:{lo} ({values[lo]:g}) must not exceed twin:control:{hi} ({values[hi]:g})")
    return problems


def inversions(spans: dict[str, tuple[float, float]]) -> list[str]:
    """The ordered pairs (ORDERED) that some values within these spans (parameter -> (lowest,
    highest) it may take) would put out of order: the pair as ranges, not one value against another."""
    out = []
    for lo, hi in ORDERED:
        if lo in spans and hi in spans and spans[lo][1] > spans[hi][0]:
            out.append(f"twin:control:{lo} may reach {spans[lo][1]:g} while twin:control:{hi} may go down to "
                       f"{spans[hi][0]:g}: keep {lo} <= {hi}")
    return out


def declared(spec: mujoco.MjSpec, dampers: tuple[str, ...]) -> tuple[Control | None, list[str]]:
    """The model's Control (None without twin:semiactive) and every problem with its declaration.

    dampers: the contract's damper names (a controlled damper must be one of them)."""
    semi = spec.text("twin:semiactive")
    law_text = spec.text("twin:control")
    numerics = {n.name[len(PREFIX):]: [float(x) for x in n.data] for n in spec.numerics if n.name.startswith(PREFIX)}
    if semi is None:
        if law_text is not None or numerics:
            return None, ["twin:control and twin:control:* need <text name=\"twin:semiactive\" data=\"DAMPERS\"/> "
                          "naming the controlled dampers"]
        return None, []
    problems = []
    listed = tuple(semi.data.split())
    if not listed:
        problems.append("twin:semiactive names no damper")
    if len(set(listed)) != len(listed):
        problems.append(f"twin:semiactive names a damper twice: {' '.join(listed)}")
    for name in listed:
        if name not in dampers:
            problems.append(f"twin:semiactive: {name!r} is not one of the model's dampers "
                            f"({', '.join(dampers) or 'none'})")
    law = law_text.data.strip() if law_text is not None else None
    if law not in LAWS:
        problems.append(f"twin:control must name the law, one of {', '.join(LAWS)}; got {law!r}")
        return None, problems
    values = {}
    for name, data in numerics.items():
        if name not in LAWS[law]:
            problems.append(f"twin:control:{name} is not a parameter of law {law!r} (its parameters: "
                            f"{', '.join(LAWS[law])})")
        elif len(data) != 1:
            problems.append(f"twin:control:{name} must hold one number, got {len(data)}")
        else:
            values[name] = data[0]
    missing = [n for n in LAWS[law] if n not in numerics]
    if missing:
        problems.append(f"law {law!r} needs " + ", ".join(f"<numeric name=\"twin:control:{n}\"/>" for n in missing))
    if not problems:
        problems += check_params(law, values)
    if any(spec.actuator(ACTUATOR_PREFIX + d) is not None for d in listed):
        problems += _check_own_actuators(spec, listed)
    return Control(law, listed, tuple((n, values[n]) for n in LAWS[law])) if not problems else None, problems


def _check_own_actuators(spec: mujoco.MjSpec, dampers) -> list[str]:
    """An actuator already named like twin's (an exported model) must be the one twin would add."""
    out = []
    for d in dampers:
        a = spec.actuator(ACTUATOR_PREFIX + d)
        if a is None:
            continue
        if (a.trntype != mujoco.mjtTrn.mjTRN_TENDON or a.target != d or a.dyntype != mujoco.mjtDyn.mjDYN_FILTER
                or a.gaintype != mujoco.mjtGain.mjGAIN_AFFINE or a.biastype != mujoco.mjtBias.mjBIAS_NONE):
            out.append(f"actuator {a.name!r} is twin's name for the controlled damper {d!r}'s actuator, but is not "
                       "the one twin builds (a filtered, velocity-proportional actuator on that tendon); rename it")
    return out


def add_actuators(spec: mujoco.MjSpec, control: Control | None, c_low: dict[str, float]) -> None:
    """One actuator per controlled damper (unless the spec holds it): force -(c_high - c_low) x tendon
    velocity x activation, the activation a first-order filter (tau_s) of the command u in [0, 1]."""
    if control is None:
        return
    v = control.values
    for d in control.dampers:
        name = control.actuator(d)
        a = spec.actuator(name)
        if a is None:
            a = spec.add_actuator(name=name, target=d, trntype=mujoco.mjtTrn.mjTRN_TENDON)
        a.dyntype = mujoco.mjtDyn.mjDYN_FILTER
        a.gaintype = mujoco.mjtGain.mjGAIN_AFFINE
        a.biastype = mujoco.mjtBias.mjBIAS_NONE
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.ctrlrange = [0.0, 1.0]
        set_actuator(a, v["c_high"] - c_low[d], v["tau_s"])


def set_actuator(a, dc: float, tau_s: float) -> None:
    """A controlled damper's actuator in a spec: its extra damping dc (N s/m) and response time."""
    gain = [0.0] * len(a.gainprm)
    gain[2] = -dc
    a.gainprm = gain
    dyn = [0.0] * len(a.dynprm)
    dyn[0] = tau_s
    a.dynprm = dyn
