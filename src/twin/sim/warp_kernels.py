"""The warp engine's own kernels around mjw.step: the spin command in, the drum angle wrapped, the
sensors recorded. Imported only when Warp is installed (twin.sim.warp_engine checks first)."""

import warp as wp


@wp.kernel
def set_ctrl(step: wp.array(dtype=wp.int32), table: wp.array2d(dtype=wp.float32), spin: int,
             ctrl: wp.array2d(dtype=wp.float32)):
    """World w's spin actuator takes its command for this step (table: steps x worlds)."""
    w = wp.tid()
    ctrl[w, spin] = table[step[0], w]


@wp.kernel
def record(step: wp.array(dtype=wp.int32), sensordata: wp.array2d(dtype=wp.float32), drum: int, wrap: int,
           huge: float,
           qpos: wp.array2d(dtype=wp.float32), qvel: wp.array2d(dtype=wp.float32),
           hist: wp.array3d(dtype=wp.float32), turns: wp.array(dtype=wp.int32),
           turns_hist: wp.array2d(dtype=wp.int32), bad: wp.array(dtype=wp.int32)):
    """After a step: its sensors (taken at the step's start, as mj_step's) into the history with
    the drum's whole turns so far; the drum angle wrapped into [0, 2 pi) (float32 resolves a
    growing angle ever worse); a world whose state is non-finite or beyond `huge` marked bad."""
    w = wp.tid()
    k = step[0]
    for j in range(sensordata.shape[1]):
        hist[w, k, j] = sensordata[w, j]
    turns_hist[w, k] = turns[w]
    a = qpos[w, drum]
    n = wp.floor(a / wp.TAU)
    if wrap != 0 and wp.isfinite(n):
        qpos[w, drum] = a - n * wp.TAU
        turns[w] = turns[w] + int(n)
    for i in range(qpos.shape[1]):
        if not (wp.abs(qpos[w, i]) <= huge):
            bad[w] = 1
    for i in range(qvel.shape[1]):
        if not (wp.abs(qvel[w, i]) <= huge):
            bad[w] = 1


@wp.kernel
def tick(step: wp.array(dtype=wp.int32)):
    step[0] = step[0] + 1
