"""The reference runner: one model compiled from the MJCF per design, the spec path every check
and refusal of TwinModel runs through (SimOptions(engine="models")). The many-world engine
(twin.sim.engine) must give its results; both are runners over the same public functions of sim
(options, rollout, trajectories, checks)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from twin.core.design import Design
from twin.core.machine import Machine
from twin.core.profiles import SpinProfile
from twin.core.trajectory import Trajectory
from twin.model.twin_model import TwinModel
from twin.sim.checks import check_steps
from twin.sim.options import SimOptions
from twin.sim.checks import check_friction_settings
from twin.sim.rollout import build_models, rollout_designs
from twin.sim.trajectories import trajectories


def simulate(twin: TwinModel, designs: Sequence[Design], machines: Sequence[Machine],
             profiles: Sequence[SpinProfile], options: SimOptions,
             progress: Callable[[int], None] | None = None, detail: str = "full") -> list[Trajectory]:
    """Every run (inputs already broadcast to one length), options.chunk designs per rollout call;
    runs outside the step envelope are checked at half the step on this runner. detail: as
    twin.sim.trajectories takes it ("full", or "drive")."""
    if not profiles:
        return []
    dt = options.timestep(twin)
    nstep = int(round(profiles[0].duration_s / dt)) + 1
    t = np.arange(nstep) * dt
    commands: dict[SpinProfile, np.ndarray] = {}  # omega(t) per distinct profile
    out: list[Trajectory] = []
    contract = twin.contract
    for start in range(0, len(designs), options.chunk):
        ds, ms = designs[start:start + options.chunk], machines[start:start + options.chunk]
        ps = profiles[start:start + options.chunk]
        models = build_models(twin, ds, ms, options)
        if start == 0:
            check_friction_settings(twin, models[0], options)
        poses = [twin.rest_pose(m) for m in models]
        state, sens, warnings = rollout_designs(models, ps, options, nstep, contract,
                                            settle=contract.cabinet_free, poses=poses)
        out += trajectories(twin, ds, ms, ps, models, poses, state, sens, warnings, t, commands, detail)
        check_steps(twin, out[start:], models, ps, options, simulate)
        if progress:
            progress(len(ds))
    return out

