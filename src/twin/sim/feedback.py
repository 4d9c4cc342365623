"""Runs of a model whose dampers follow a feedback law: many washers in one MjModel, stepped from
Python with the law computed for all of them at once (vectorised) at every sample.

A feedback command depends on the run, so it cannot be given to mujoco.rollout beforehand. The
washers of a chunk are loaded into one many-world model (twin.sim.engine.Worlds, the same writer
and checks as every run), and each step sets every world's spin and damper controls, steps the
model once and records its state and sensors as mujoco.rollout would (sensors of step k read at its
start). A model that stalls or warns (one washer blew up) has each of its washers run again alone,
so one bad design never spoils the others.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from twin.core.design import Design
from twin.core.machine import Machine
from twin.core.profiles import SpinProfile
from twin.core import names
from twin.sim import control as control_mod
from twin.core.trajectory import Trajectory
from twin.sim.checks import check_steps
from twin.sim.engine import FULL, WORLDS, base_for
from twin.sim.options import SimOptions
from twin.sim.rollout import drive_controls
from twin.sim.trajectories import trajectories

WORLDS_PER_MODEL = WORLDS["plain"]


def simulate(twin, designs: Sequence[Design], machines: Sequence[Machine], profiles: Sequence[SpinProfile],
             options: SimOptions, progress: Callable[[int], None] | None = None,
             detail: str = "full") -> list[Trajectory]:
    """The runner of a feedback law (inputs already broadcast): every trajectory, complete (detail
    "drive": what a drive record reads, twin.sim.trajectories)."""
    out: list[Trajectory] = []
    per = options.worlds or WORLDS_PER_MODEL
    for start in range(0, len(designs), per):
        ds, ms, ps = (list(x[start:start + per]) for x in (designs, machines, profiles))
        out += _chunk(twin, ds, ms, ps, options, detail)
        if progress:
            progress(len(ds))
    return out


def _chunk(twin, ds, ms, ps, options: SimOptions, detail: str = "full") -> list[Trajectory]:
    base = base_for(twin, options, "full", ds[0], ms[0])
    dt = options.timestep(twin)
    nstep = int(round(ps[0].duration_s / dt)) + 1
    t = np.arange(nstep) * dt
    with base.lock:
        models = [base.design_model(d, m) for d, m in zip(ds, ms)]
        poses = [twin.rest_pose(m, base.data) for m in models]
    try:
        worlds = base.worlds(len(models)) if len(models) > 1 and base.can_batch else None
        trajs = (_run(twin, base, worlds, ds, ms, ps, models, poses, nstep, dt, t, detail=detail)
                 if worlds or len(ds) == 1 else None)
        if trajs is None:  # a washer blew up and stopped the model, or they cannot share one: each alone
            trajs = [tr for i in range(len(ds)) for tr in
                     _run(twin, base, None, ds[i:i + 1], ms[i:i + 1], ps[i:i + 1], models[i:i + 1], poses[i:i + 1],
                          nstep, dt, t, alone=True, detail=detail)]
    finally:
        with base.lock:
            base.release(models)
    check_steps(twin, trajs, models, ps, options, simulate)
    return trajs


def _run(twin, base, worlds, ds, ms, ps, models, poses, nstep, dt, t, alone=False, detail="full"):
    """Step the washers together (worlds) or one washer alone; their trajectories, or None when the
    many-world model stalled (alone: MuJoCo's own reset marks the run diverged)."""
    c = twin.contract
    control = c.control
    n = len(models)
    if worlds is not None:
        with worlds.lock:
            m = worlds.load(models)
            state0 = worlds.initial_state(m, poses)
        drive = {a: worlds.actuator[:, a] for a in drive_controls(base.model, ps[0], np.zeros(1), c.spin_actuator,
                                                                    c.drum_joint)}
        dampers = worlds.actuator[:, [base.model.actuator(a).id for a in control.actuators]]
        acc_cols = worlds.sensordata[:, _cols(base.model, names.SENSOR_TUB_ACC)]
        speed_cols = worlds.sensordata[:, _cols(base.model, names.SENSOR_DRUM_SPEED)][:, 0]
    else:
        m = models[0]
        d0 = mujoco.MjData(m)
        if poses[0] is not None:
            d0.qpos[:] = poses[0]
        state0 = np.empty(mujoco.mj_stateSize(m, FULL))
        mujoco.mj_getState(m, d0, state0, FULL)
        drive = {a: np.array([a]) for a in drive_controls(m, ps[0], np.zeros(1), c.spin_actuator, c.drum_joint)}
        dampers = np.array([[m.actuator(a).id for a in control.actuators]])
        acc_cols = _cols(m, names.SENSOR_TUB_ACC)[None, :]
        speed_cols = _cols(m, names.SENSOR_DRUM_SPEED)[None, :][:, 0]
    t_mid = (np.arange(nstep) + 0.5) * dt
    drive_u = [drive_controls(models[i], ps[i], t_mid, c.spin_actuator, c.drum_joint) for i in range(n)]
    drive_u = {a: np.array([u[a] for u in drive_u]) for a in drive}
    law = control_mod.Amplitude([control_mod.params_of(x, control) for x in models], dt)
    every, delay = law.timing.every, law.timing.delay
    data = mujoco.MjData(m)
    mujoco.mj_setState(m, data, state0, FULL)
    state = np.empty((nstep, mujoco.mj_stateSize(m, FULL)))
    sens = np.empty((nstep, m.nsensordata))
    u_steps = np.zeros((nstep, n))
    pending: dict[int, np.ndarray] = {}  # step -> commands that take effect then
    u = np.zeros(n)
    warnings: list[str] = []
    mujoco.set_mju_user_warning(warnings.append)
    try:
        for k in range(nstep):
            if k in pending:
                u = pending.pop(k)
            for a, ids in drive.items():
                data.ctrl[ids] = drive_u[a][:, k]
            data.ctrl[dampers] = u[:, None]
            u_steps[k] = u
            mujoco.mj_step(m, data)
            mujoco.mj_getState(m, data, state[k], FULL)
            sens[k] = data.sensordata
            if k % every == 0:  # the reading made during this step (at its start)
                acc = sens[k][acc_cols]
                pending[k + delay] = law.step(acc[:, [0, 2]], sens[k][speed_cols]).copy()
    finally:
        mujoco.set_mju_user_warning(None)
    if worlds is not None:
        if warnings or not np.all(np.diff(state[:, 0]) > 0):
            return None
        st = worlds.states(state, n, np.empty((n, nstep, worlds.state.shape[1])))
        se = worlds.sensors(sens, n, np.empty((n, nstep, worlds.sensordata.shape[1])))
    else:
        st, se = state[None], sens[None]
    trajs = trajectories(twin, ds, ms, ps, models, poses, st, se, warnings, t, {}, detail)
    for i, tr in enumerate(trajs):
        for d in control.dampers:
            tr.control[d]["u"] = u_steps[:, i].copy()
    return trajs


def _cols(model: mujoco.MjModel, sensor: str) -> np.ndarray:
    i = model.sensor(sensor).id
    return np.arange(model.sensor_adr[i], model.sensor_adr[i] + model.sensor_dim[i])
