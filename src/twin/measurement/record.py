"""Accelerometer records: the format and the in-memory record every other step reads.

The record format (CSV with a header row): ``t`` (s, optional when the sample rate is given),
``ax``, ``ay``, ``az`` -- acceleration of the tub in m/s^2 (or g), ax across the drum axis (the
twin's x), ay along it, az vertical (z, up; it carries +1 g at rest when the sensor sees gravity).
"""

from __future__ import annotations

import dataclasses

import numpy as np


STANDARD_G = 9.80665  # m/s^2 per g: the unit of --units g and of the sensor range
COLUMNS = ("ax", "ay", "az")
UNITS = {"m/s2": 1.0, "g": STANDARD_G}


@dataclasses.dataclass(frozen=True)
class Record:
    """An accelerometer record on a uniform grid: t (n,) s, acc (n, 3) m/s^2 as (ax, ay, az)."""

    t: np.ndarray
    acc: np.ndarray
    fs_hz: float
    source: str = "<memory>"
    note: str = ""
    units: str = "m/s2"  # the units the file was read in (acc is always m/s^2)
    checks: dict | None = None  # what check_record saw; None: not checked yet (estimate checks it)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    def as_dict(self) -> dict:
        return {"source": self.source, "samples": int(self.t.size), "fs_hz": self.fs_hz,
                "t_start_s": float(self.t[0]), "duration_s": self.duration_s, "units": self.units,
                "note": self.note, "checks": self.checks}
