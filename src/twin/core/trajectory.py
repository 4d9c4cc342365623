"""One simulated run as plain arrays: what the sim layer produces and the metrics read."""

from __future__ import annotations

import dataclasses

import numpy as np

from twin.core import names
from twin.core.design import Design
from twin.core.machine import Machine
from twin.core.profiles import SpinProfile


@dataclasses.dataclass
class Trajectory:
    """One simulated run, sampled every timestep from t = 0 to the profile's duration.

    x, z: tub centre displacement from its rest pose (m); angle (rad) and spin (rad/s) of the drum;
    acc: accelerometer on the tub (m/s^2, site frame, includes gravity when it is on);
    tension: axial force of each element (N, > 0 pulls), in `elements` order (tension_note says
    what it includes); force: the dynamic force the group puts on the cabinet, world (x, z) (N).
    spin_error_max: the worst |drum speed - command| (rad/s); rest_offset: the rest pose's offset
    from the drawn one per tub DOF (m or rad; xml rest lengths under gravity sag).
    control: per semi-active damper, its series u (command), s (state), c_Ns_per_m, force_N
    (its viscous force, > 0 pulls) and power_W (what it dissipates); empty for passive models.
    drive_torque: the motor's torque on the drum (N m, twin.sim.drive) at each sample, None where
    the run did not compute it (runs for metrics only).
    """

    design: Design
    machine: Machine
    profile: SpinProfile
    t: np.ndarray
    x: np.ndarray
    z: np.ndarray
    angle: np.ndarray
    spin: np.ndarray
    spin_command: np.ndarray
    acc: np.ndarray
    tension: np.ndarray
    force: np.ndarray
    status: str = "ok"
    message: str = ""
    elements: tuple[str, ...] = names.ELEMENTS
    extra: dict = dataclasses.field(default_factory=dict)  # 3D / floor series: tub_quat, cabinet_pos, ...
    spin_error_max: float = 0.0
    rest_offset: tuple[float, ...] = ()
    tension_note: str = "spring and viscous force"
    step_check: dict | None = None
    control: dict = dataclasses.field(default_factory=dict)
    drive_torque: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0

    @property
    def f_hor(self) -> np.ndarray:
        """Horizontal force on the cabinet (N, +x)."""
        return self.force[:, 0]

    @property
    def f_ver(self) -> np.ndarray:
        """Vertical force on the cabinet (N), positive downward (pressing the cabinet on the floor)."""
        return -self.force[:, 1]
