"""How a run integrates (SimOptions), and what every compiled model gets before it runs.

The options are the engine-independent half of a run: integrator, step, gravity, threads, chunk
size, the step check and which runner (the many-world engine or one compiled model per design).
"""

from __future__ import annotations

import dataclasses
import math
import os

import mujoco
import numpy as np

from twin.core.errors import InputError
from twin.model.twin_model import INTEGRATORS, TwinModel

CHECK_STEP = ("auto", "always", "never")
# twin.sim.engine (many washers per MjModel), one compiled model per design, or MuJoCo Warp (twin.sim.warp_engine)
ENGINES = ("worlds", "models", "warp")


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """How to integrate. None takes the model's own <option> (timestep, integrator, gravity).

    check_step: auto (repeat at half the step only outside the validated envelope), always, never.
    engine: worlds (twin.sim.engine: designs written into compiled models, many per MjModel) or models
    (one model compiled from the MJCF per design); both give the same results. warp: MuJoCo Warp
    (twin.sim.warp_engine, float32, on a CUDA device when there is one, else the CPU), the same results
    within 2e-4. worlds: washers per MjModel (None: twin.sim.engine's measured choice); on warp, worlds
    per device batch (None: the device's default). beyond_declared: run design values outside the
    ranges the model declares (twin:bounds, twin:levels) on purpose; by default they are refused
    (twin.model.admissible).
    """

    timestep_s: float | None = None
    integrator: str | None = None
    gravity: bool | None = None
    nthread: int | None = None  # None: all cores
    chunk: int = 64  # designs per rollout call (bounds memory)
    check_step: str = "auto"
    engine: str = "worlds"
    worlds: int | None = None
    beyond_declared: bool = False

    def __post_init__(self):
        if self.integrator is not None and self.integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {self.integrator!r}; expected one of {', '.join(INTEGRATORS)}")
        if self.timestep_s is not None and not (self.timestep_s > 0 and math.isfinite(self.timestep_s)):
            raise InputError(f"timestep must be > 0 s, got {self.timestep_s!r}")
        if self.chunk < 1:
            raise InputError(f"chunk must be >= 1, got {self.chunk!r}")
        if self.check_step not in CHECK_STEP:
            raise InputError(f"check_step must be one of {', '.join(CHECK_STEP)}, got {self.check_step!r}")
        if self.engine not in ENGINES:
            raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.worlds is not None and self.worlds < 1:
            raise InputError(f"worlds must be >= 1, got {self.worlds!r}")

    def threads(self) -> int:
        return max(1, self.nthread or os.cpu_count() or 1)

    def timestep(self, twin: TwinModel) -> float:
        return self.timestep_s if self.timestep_s is not None else twin.options.timestep_s

    def integrator_of(self, twin: TwinModel) -> str:
        return self.integrator if self.integrator is not None else twin.options.integrator

    def describe(self, twin: TwinModel) -> dict:
        """What a run used (for JSON and sweep sidecars)."""
        g = twin.gravity_vector(self.gravity)
        return {"name": self.integrator_of(twin), "timestep_s": self.timestep(twin), "gravity": bool(np.any(g)),
                "gravity_m_s2": [float(x) for x in g], "check_step": self.check_step} | (
                    {"beyond_declared": True} if self.beyond_declared else {})  # design values left the declared ranges



def has_friction(model: mujoco.MjModel) -> bool:
    return bool(np.any(model.tendon_frictionloss > 0) or np.any(model.dof_frictionloss > 0))


def has_constraints(model: mujoco.MjModel) -> bool:
    """Whether anything can ever make a constraint: contacts, limits, equalities or friction loss."""
    can_touch = bool(np.any((model.geom_contype[:, None] & model.geom_conaffinity[None, :]) != 0))
    return (can_touch or model.npair > 0 or model.neq > 0 or bool(np.any(model.jnt_limited))
            or bool(np.any(model.tendon_limited)) or has_friction(model))


def options_into(model: mujoco.MjModel) -> None:
    """Set what every compiled model runs with: no collision or constraint solver when nothing can make a constraint."""
    if not has_constraints(model):  # skip collision and the constraint solver: a 20 % saving
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)

