"""The contract between the MJCF and the code: every element name the code looks up."""

TUB_BODY = "tub"
DRUM_BODY = "drum"
UNBALANCE_BODY = "unbalance"
CABINET_BODY = "cabinet"
TUB_JOINTS = ("tub_x", "tub_z")
DRUM_JOINT = "drum_spin"
SPIN_ACTUATOR = "spin"

SPRINGS = ("spring1", "spring2")
DAMPERS = ("damper1", "damper2")
ELEMENTS = SPRINGS + DAMPERS
# Sign of the x component of each element's vector (tub attachment -> cabinet anchor);
# springs point up (+z), dampers down (-z). PAPER.md section 1 table.
ELEMENT_SIGNS = {
    "spring1": (+1, +1),
    "spring2": (-1, +1),
    "damper1": (+1, -1),
    "damper2": (-1, -1),
}


def tub_site(element: str) -> str:
    return f"{element}_tub"


def cabinet_site(element: str) -> str:
    return f"{element}_cabinet"


# Sensors (sensordata slices are looked up by these names).
SENSOR_TUB_POS = "tub_pos"
SENSOR_TUB_VEL = "tub_vel"
SENSOR_TUB_ACC = "tub_acc"
SENSOR_DRUM_ANGLE = "drum_angle"
SENSOR_DRUM_SPEED = "drum_speed"


def sensor_length(element: str) -> str:
    return f"{element}_length"


def sensor_velocity(element: str) -> str:
    return f"{element}_velocity"


def sensor_tub_pos(element: str) -> str:
    return f"{element}_tub_pos"


def sensor_cabinet_pos(element: str) -> str:
    return f"{element}_cabinet_pos"


def required_sensors() -> list[str]:
    names = [SENSOR_TUB_POS, SENSOR_TUB_VEL, SENSOR_TUB_ACC, SENSOR_DRUM_ANGLE, SENSOR_DRUM_SPEED]
    for e in ELEMENTS:
        names += [sensor_length(e), sensor_velocity(e), sensor_tub_pos(e), sensor_cabinet_pos(e)]
    return names


# Machine parameters stored in the MJCF as <custom><numeric>.
NUMERIC_MACHINE_MASS = "machine_mass_kg"
NUMERIC_FRICTION = "friction"
NUMERIC_DESIGN = "design"
SENSOR_TUB_QUAT = "tub_quat"
SENSOR_CABINET_POS = "cabinet_pos"
