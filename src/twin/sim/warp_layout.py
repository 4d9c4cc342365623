"""The layouts the warp engine's host code and its kernels (twin.sim.warp_kernels) share: a
world's profile parameters, the sensor slots, the signals the measures read each step, the
values kept from step 0, and the reductions (their kinds and state). Plain numbers: the kernels
read them as constants."""

from twin.core.units import GRAVITY, RPM
from twin.sim import control

GRAVITY_D = GRAVITY  # twin.core.metrics.stepping_margin's g
RPM_D = RPM
SUBSAMPLES = control.SUBSAMPLES  # the schedule's points per step

# a world's spin profile (twin.core.profiles.SpinProfile), one row per world
KIND_RAMP, KIND_UPDOWN, KIND_TABLE = 0, 1, 2
(P_KIND, P_N, P_TAU, P_PLATEAU, P_PLATEAU_W, P_PLATEAU_S, P_W_END, P_DOWN_AT, P_TAU_DOWN, P_W_DOWN,
 P_TABLE_AT, P_TABLE_N) = range(12)
NPROFILE = 12

# a world's machine and measure parameters
P_MACHINE_MASS, P_FRICTION, P_CABINET_MASS, P_SPIN_UP_LEVEL = range(4)
NPARAMS = 4

# sensor slots (sensordata addresses; -1: the model has no such sensor)
A_TUB_POS, A_DRUM_SPEED, A_CAB_POS, A_CAB_QUAT, A_TUB_QUAT, A_FRONT, A_REAR, A_CAB_COM = range(8)
NADR = 8
# per group body: (body id, com acceleration, com position, frame quaternion, angular velocity, angular acceleration)
# per foot: (position, touch sensor)

# the signals, each step
(S_X, S_Z, S_RADIAL, S_EXCURSION, S_MARGIN, S_FX, S_FZ, S_SPIN, S_ABS_SPIN, S_SPIN_ERROR,
 S_ROCK, S_ABS_ROCK, S_ABS_ROLL, S_ABS_YAW, S_TILT,
 S_FRONT_X, S_FRONT_Z, S_FRONT_RADIAL, S_REAR_X, S_REAR_Z, S_REAR_RADIAL,
 S_SLIDE, S_LIFT, S_ABS_CAB_YAW, S_TRANSLATIONAL, S_ROTATIONAL, S_LIFT_MARGIN, S_TOUCH) = range(28)
MAXFEET = 8
NSIGNALS = S_TOUCH + MAXFEET

# values kept from step 0
F_POS, F_TUB_QUAT, F_FRONT, F_CAB_POS, F_CAB_QUAT, F_FOOT_Z = 0, 3, 7, 13, 16, 20
F_ARM = F_FOOT_Z + MAXFEET
NFIRST = F_ARM + 1

# reductions: a refined peak, a plain extreme, a sum, the last value, and the first crossing of the
# spin-up level (its step, the value before it and the value at it, one reduction each)
RED_PEAK, RED_MAX, RED_SUM, RED_LAST, RED_CROSS_STEP, RED_CROSS_BEFORE, RED_CROSS_AT = range(7)
# a reduction's state
R_BEST, R_PREV, R_NEXT, R_HAS_PREV, R_PENDING, R_LAST, R_COUNT = range(7)
NSTATE = 7
