"""Machine parameters the paper does not give (docs/paper.md#what-the-paper-does-not-give): masses, unbalance, friction."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from twin.core.errors import InputError

FIELDS = (
    "group_mass_kg",
    "unbalance_mass_kg",
    "unbalance_radius_m",
    "unbalance_angle_rad",
    "machine_mass_kg",
    "friction",
    "unbalance_offset_m",
    "motor_torque_limit_Nm",
    "speed_kp_Nms",
    "speed_ki_Nm",
)
# Short aliases accepted by --set on the command line.
ALIASES = {"m": "group_mass_kg", "mu": "unbalance_mass_kg", "r": "unbalance_radius_m",
           "beta0": "unbalance_angle_rad", "M": "machine_mass_kg", "fc": "friction",
           "ey": "unbalance_offset_m", "torque": "motor_torque_limit_Nm", "kp": "speed_kp_Nms",
           "ki": "speed_ki_Nm"}
UNLIMITED = math.inf  # motor_torque_limit_Nm of a drive without a torque limit
MODEL_SERVO = 0.0  # speed_kp_Nms of the drive the model draws: its velocity servo's own gain
NO_INTEGRAL = 0.0  # speed_ki_Nm of a drive without integral action
DRIVE_DEFAULTS = {"motor_torque_limit_Nm": UNLIMITED, "speed_kp_Nms": MODEL_SERVO, "speed_ki_Nm": NO_INTEGRAL}


@dataclasses.dataclass(frozen=True)
class Machine:
    """Everything that translates with the tub, the unbalance on the drum, and the stepping data.

    group_mass_kg includes tub, drum and unbalance. unbalance_angle_rad is beta at t = 0, measured
    from +x towards +z. machine_mass_kg (cabinet + group) and friction enter the stepping check
    (and, on a model whose cabinet stands on feet, set the cabinet's mass and the feet's friction).
    motor_torque_limit_Nm bounds the drive's torque on the drum (the spin actuator's forcerange
    times its gear); inf (the default, and what as_dict leaves out) writes no limit (a model's own
    forcerange, which TwinModel.machine reads back as this limit, then stays as the XML has it).

    The drive's speed loop (docs/unbalance.md#the-drives-speed-loop): speed_kp_Nms, its proportional
    gain, the drum torque per rad/s of speed error (N m s/rad; the spin actuator's kv times its gear
    squared), 0 (the default) for the model's own velocity servo; speed_ki_Nm, its integral gain, the
    drum torque per rad of accumulated speed error (N m/rad), 0 (the default) for none. With
    speed_ki_Nm > 0 the drive is a PI speed controller: twin adds an integrated-velocity actuator on
    the drum hinge beside the spin servo, and a torque limit then bounds their sum (the hinge's
    actuatorfrcrange) and the integral term alone. Both defaults are what as_dict leaves out.
    """

    group_mass_kg: float = 40.0
    unbalance_mass_kg: float = 0.712
    unbalance_radius_m: float = 0.25
    unbalance_angle_rad: float = 0.0
    machine_mass_kg: float = 70.0
    friction: float = 0.2
    unbalance_offset_m: float = 0.0  # along the drum axis (+y, towards the rear); 3D models only
    motor_torque_limit_Nm: float = UNLIMITED
    speed_kp_Nms: float = MODEL_SERVO
    speed_ki_Nm: float = NO_INTEGRAL

    def __post_init__(self):
        for name in FIELDS:
            v = getattr(self, name)
            unlimited = name == "motor_torque_limit_Nm" and v == UNLIMITED
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) or unlimited):
                raise InputError(f"machine {name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not self.motor_torque_limit_Nm > 0:
            raise InputError(f"machine motor_torque_limit_Nm must be > 0 N m, got {self.motor_torque_limit_Nm!r}")
        if self.speed_kp_Nms < 0:
            raise InputError(f"machine speed_kp_Nms must be >= 0 N m s/rad (0: the model's own velocity servo), "
                             f"got {self.speed_kp_Nms!r}")
        if self.speed_ki_Nm < 0:
            raise InputError(f"machine speed_ki_Nm must be >= 0 N m/rad (0: no integral action), got {self.speed_ki_Nm!r}")
        for name in ("group_mass_kg", "unbalance_mass_kg", "unbalance_radius_m", "machine_mass_kg"):
            if getattr(self, name) <= 0:
                raise InputError(f"machine {name} must be > 0, got {getattr(self, name)!r}")
        if self.friction < 0:
            raise InputError(f"machine friction must be >= 0, got {self.friction!r}")
        if self.machine_mass_kg <= self.group_mass_kg:
            raise InputError(
                f"machine machine_mass_kg ({self.machine_mass_kg}) must exceed group_mass_kg ({self.group_mass_kg}): "
                "the machine is the cabinet plus the oscillation group")
        if self.unbalance_mass_kg >= self.group_mass_kg:
            raise InputError(
                f"machine unbalance_mass_kg ({self.unbalance_mass_kg}) must be less than "
                f"group_mass_kg ({self.group_mass_kg})")

    @property
    def torque_limited(self) -> bool:
        return math.isfinite(self.motor_torque_limit_Nm)

    @property
    def speed_integral(self) -> bool:
        """Whether the drive's speed loop integrates its error (a PI speed controller)."""
        return self.speed_ki_Nm > 0

    def as_dict(self) -> dict[str, float]:
        """Every parameter; the drive's only where they are not its defaults (the torque limit where there
        is one: JSON has no infinity; the speed loop's gains where they are set)."""
        return {f: getattr(self, f) for f in FIELDS if f not in DRIVE_DEFAULTS or getattr(self, f) != DRIVE_DEFAULTS[f]}

    def replace(self, **changes: float) -> "Machine":
        changes = {ALIASES.get(k, k): v for k, v in changes.items()}
        unknown = sorted(set(changes) - set(FIELDS))
        if unknown:
            raise InputError(f"unknown machine parameter {unknown[0]!r}; expected one of {', '.join(FIELDS)}")
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, d: dict, base: "Machine | None" = None) -> "Machine":
        """Machine from a (possibly partial) dict of parameters, or {"machine": {...}} holding one;
        missing keys come from base (the defaults). Keys starting with _ are notes ("_source"); any
        other key beside "machine" is refused by name, never dropped."""
        if not isinstance(d, dict):
            raise InputError("machine JSON must be an object of parameter names to numbers")
        d = {k: v for k, v in d.items() if not str(k).startswith("_")}  # "_comment", "_source" keys
        if "machine" in d:
            beside = sorted(k for k in d if k != "machine")
            if beside:
                raise InputError(f"machine JSON holds {', '.join(repr(k) for k in beside)} beside \"machine\": give "
                                 "the parameters in one place (inside \"machine\", or at top level without it)")
            if not isinstance(d["machine"], dict):
                raise InputError(f"machine JSON's \"machine\" must be an object of parameter names to numbers, "
                                 f"got {d['machine']!r}")
            d = {k: v for k, v in d["machine"].items() if not str(k).startswith("_")}
        return (base or cls()).replace(**d)

    @classmethod
    def load(cls, path: str | Path, base: "Machine | None" = None) -> "Machine":
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise InputError(f"cannot read machine file {str(p)!r}: {e.strerror}") from None
        except UnicodeDecodeError:
            raise InputError(f"machine file {str(p)!r} is not UTF-8 text") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise InputError(f"machine file {str(p)!r} is not valid JSON: {e.msg} at line {e.lineno}") from None
        try:
            return cls.from_dict(data, base)
        except InputError as e:
            raise InputError(f"machine file {str(p)!r}: {e}") from None
