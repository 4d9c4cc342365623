"""Spin-speed profiles omega(t) for the drum: the paper's ramp, up-hold-down, or a measured table."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from twin.core.csvfile import read_rows
from twin.core.errors import InputError
from twin.core.units import RPM  # rad/s per rpm, here for the profiles' users

KINDS = ("ramp", "updown", "table")
# How long a run lasts when no duration is given: the paper's 12 s ramp; an up-hold-down run (the
# rig's run-up and stop) 20 s, its stop at 0.6 of that.
DEFAULT_DURATION_S = {"ramp": 12.0, "updown": 20.0}


@dataclasses.dataclass(frozen=True)
class SpinProfile:
    """Drum speed command.

    ramp:   omega = N (1 - exp(-t/tau))  (the paper's eq. 3; N = rpm, tau = tau_s)
    updown: the ramp up to down_at_s, then exp decay with tau_down_s (the rig's run-up and stop)
    table:  piecewise-linear rpm(t) through (times_s, rpms); constant after the last point

    Plateau (ramp and updown, optional): the drive first holds the setpoint plateau_rpm for
    plateau_s seconds from the start, then switches it to rpm; the command follows its setpoint
    as the same first-order lag (tau) throughout, so omega is continuous and domega its exact
    derivative. plateau_s = 0 (or no plateau_rpm) is the plain ramp, bit for bit.
    """

    kind: str = "ramp"
    rpm: float = 900.0
    tau_s: float = 1.8
    duration_s: float = 12.0
    down_at_s: float | None = None
    tau_down_s: float | None = None
    times_s: tuple[float, ...] = ()
    rpms: tuple[float, ...] = ()
    source: str | None = None
    plateau_rpm: float | None = None
    plateau_s: float = 0.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise InputError(f"unknown profile kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        for name in ("rpm", "tau_s", "duration_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"profile {name} must be a finite number, got {v!r}")
        if self.duration_s <= 0:
            raise InputError(f"duration must be > 0 s, got {self.duration_s!r}")
        if self.tau_s <= 0:
            raise InputError(f"profile tau_s must be > 0 s, got {self.tau_s!r}")
        if self.rpm < 0:
            raise InputError(f"profile rpm must be >= 0, got {self.rpm!r}")
        if self.kind == "updown":
            if self.down_at_s is None:
                object.__setattr__(self, "down_at_s", 0.6 * self.duration_s)
            if self.tau_down_s is None:
                object.__setattr__(self, "tau_down_s", self.tau_s)
            if not (0 < self.down_at_s) or self.tau_down_s <= 0:
                raise InputError("updown profile needs down_at_s > 0 and tau_down_s > 0")
        if self.kind == "table":
            t = np.asarray(self.times_s, float)
            w = np.asarray(self.rpms, float)
            if t.size < 2 or t.size != w.size:
                raise InputError("table profile needs at least two (t, rpm) points")
            if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w))):
                raise InputError("table profile has non-finite values")
            if np.any(np.diff(t) <= 0):
                raise InputError("table profile times must increase strictly")
            if np.any(w < 0):
                raise InputError("table profile rpm must be >= 0")
            if w[0] != 0:
                raise InputError(f"table profile must start at 0 rpm (the drum starts at rest), got {w[0]:g} rpm")
        self._check_plateau()

    def _check_plateau(self) -> None:
        if self.plateau_rpm is None:
            if self.plateau_s != 0:
                raise InputError("a plateau duration needs a plateau speed (plateau_rpm)")
            return
        if self.kind == "table":
            raise InputError("a table profile gives its speeds itself; it takes no plateau")
        for name in ("plateau_rpm", "plateau_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"profile {name} must be a finite number, got {v!r}")
        if not 0 <= self.plateau_rpm <= self.rpm:
            raise InputError(f"profile plateau_rpm must lie in [0, rpm = {self.rpm:g}], got {self.plateau_rpm:g}")
        end = self.down_at_s if self.kind == "updown" else self.duration_s
        if not 0 <= self.plateau_s < end:
            raise InputError(f"profile plateau_s must lie in [0, {end:g}) s (before the "
                             f"{'stop' if self.kind == 'updown' else 'end of the run'}), got {self.plateau_s:g}")

    @property
    def top_rpm(self) -> float:
        """The speed the profile drives to: rpm (the ramp's asymptote), or a table's highest point."""
        return float(max(self.rpms)) if self.kind == "table" else float(self.rpm)

    @property
    def has_plateau(self) -> bool:
        return self.plateau_rpm is not None and self.plateau_s > 0

    def _up(self, t: np.ndarray) -> np.ndarray:
        """The run-up command (rad/s): the eq. 3 ramp, or plateau then ramp (see the class docstring)."""
        n, tt = self.rpm * RPM, np.maximum(t, 0.0)
        if not self.has_plateau:
            return n * -np.expm1(-tt / self.tau_s)
        p, end = self.plateau_rpm * RPM, self.plateau_s
        w_end = p * -math.expm1(-end / self.tau_s)
        return np.where(tt < end, p * -np.expm1(-tt / self.tau_s),
                        w_end + (n - w_end) * -np.expm1(-(tt - end) / self.tau_s))

    def _dup(self, t: np.ndarray) -> np.ndarray:
        """d/dt of _up (rad/s^2); right derivative at the setpoint switch."""
        n, tt = self.rpm * RPM, np.maximum(t, 0.0)
        if not self.has_plateau:
            return n / self.tau_s * np.exp(-tt / self.tau_s)
        p, end = self.plateau_rpm * RPM, self.plateau_s
        w_end = p * -math.expm1(-end / self.tau_s)
        return np.where(tt < end, p / self.tau_s * np.exp(-tt / self.tau_s),
                        (n - w_end) / self.tau_s * np.exp(-(tt - end) / self.tau_s))

    def _down_from(self) -> float:
        """The command (rad/s) at down_at_s, where the updown profile starts to stop."""
        if not self.has_plateau:
            return self.rpm * RPM * -math.expm1(-self.down_at_s / self.tau_s)
        return float(self._up(np.array(self.down_at_s)))

    def omega(self, t) -> np.ndarray:
        """Commanded drum speed in rad/s at times t (s)."""
        t = np.asarray(t, float)
        if self.kind == "table":
            return np.interp(t, self.times_s, self.rpms) * RPM
        up = self._up(t)
        if self.kind == "ramp":
            return up
        w_down = self._down_from()
        down = w_down * np.exp(-np.maximum(t - self.down_at_s, 0.0) / self.tau_down_s)
        return np.where(t < self.down_at_s, up, down)

    def domega(self, t) -> np.ndarray:
        """Commanded drum acceleration in rad/s^2 at times t (s); right derivative at table corners."""
        t = np.asarray(t, float)
        if self.kind == "table":
            tt = np.asarray(self.times_s)
            slope = np.diff(np.asarray(self.rpms)) / np.diff(tt) * RPM
            i = np.searchsorted(tt, t, side="right") - 1
            inside = (i >= 0) & (i < slope.size)
            return np.where(inside, slope[np.clip(i, 0, slope.size - 1)], 0.0)
        up = self._dup(t)
        if self.kind == "ramp":
            return up
        w_down = self._down_from()
        down = -w_down / self.tau_down_s * np.exp(-np.maximum(t - self.down_at_s, 0.0) / self.tau_down_s)
        return np.where(t < self.down_at_s, up, down)

    def as_dict(self) -> dict:
        d = {"kind": self.kind, "rpm": self.rpm, "tau_s": self.tau_s, "duration_s": self.duration_s}
        if self.kind == "updown":
            d.update(down_at_s=self.down_at_s, tau_down_s=self.tau_down_s)
        if self.kind == "table":
            d.update(source=self.source, points=len(self.times_s), rpm=float(max(self.rpms)))
        if self.plateau_rpm is not None:
            d.update(plateau_rpm=self.plateau_rpm, plateau_s=self.plateau_s)
        return d

    def replace(self, **changes) -> "SpinProfile":
        return dataclasses.replace(self, **changes)

    @classmethod
    def of_kind(cls, kind: str, rpm: float | None = None, tau_s: float | None = None,
                duration_s: float | None = None, **given) -> "SpinProfile":
        """A ramp or updown profile; what is None takes the default (rpm, tau_s, and the kind's
        DEFAULT_DURATION_S). given: the other fields (down_at_s, plateau_rpm, plateau_s; None: default)."""
        if kind not in DEFAULT_DURATION_S:
            raise InputError(f"of_kind makes a {' or '.join(DEFAULT_DURATION_S)} profile, not {kind!r} "
                             f"(a table profile comes from its points: SpinProfile.from_csv)")
        fields = {k: v for k, v in dict(rpm=rpm, tau_s=tau_s, duration_s=duration_s, **given).items()
                  if v is not None}
        return cls(kind=kind, **({"duration_s": DEFAULT_DURATION_S[kind]} | fields))

    @classmethod
    def from_csv(cls, path: str | Path, duration_s: float | None = None) -> "SpinProfile":
        """Piecewise-linear profile from a CSV with header columns t (s) and rpm."""
        p = Path(path)
        header, rows = read_rows(p, f"profile CSV {str(p)!r}", skip_blank=True)
        missing = [c for c in ("t", "rpm") if c not in header]
        if missing:
            raise InputError(f"profile CSV {str(p)!r} lacks column(s) {missing}; found {header}")
        other = [c for c in header if c not in ("t", "rpm")]
        if other:
            raise InputError(f"profile CSV {str(p)!r} holds column(s) {other} beside t and rpm; a profile's columns "
                             "are t,rpm")
        if len(header) != 2:
            raise InputError(f"profile CSV {str(p)!r} names a column twice ({','.join(header)})")
        it, ir = header.index("t"), header.index("rpm")
        ts, ws = [], []
        for n, row in rows:
            try:
                t, w = float(row[it]), float(row[ir])
            except (ValueError, IndexError):
                raise InputError(f"profile CSV {str(p)!r} line {n}: t and rpm must be numbers, got {row}") from None
            if not (math.isfinite(t) and math.isfinite(w)):
                raise InputError(f"profile CSV {str(p)!r} line {n}: non-finite value")
            ts.append(t)
            ws.append(w)
        if len(ts) < 2:
            raise InputError(f"profile CSV {str(p)!r} needs at least two rows")
        if any(b <= a for a, b in zip(ts, ts[1:])):
            raise InputError(f"profile CSV {str(p)!r}: t must increase strictly")
        return cls(kind="table", rpm=max(ws), duration_s=duration_s or ts[-1],
                   times_s=tuple(ts), rpms=tuple(ws), source=str(p))
