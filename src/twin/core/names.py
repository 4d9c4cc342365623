"""Default names of the parts a model must have, and of the sensors twin reads.

A model may rename its parts in <custom> (twin.model.contract); these are the names used when it does not.
"""

TUB_BODY = "tub"
DRUM_BODY = "drum"
UNBALANCE_BODY = "unbalance"
CABINET_BODY = "cabinet"
TUB_JOINTS = ("tub_x", "tub_z")  # washer2d's slide joints (the contract accepts any slide/free joints)
DRUM_JOINT = "drum_spin"
SPIN_ACTUATOR = "spin"
# The integral term of a PI speed loop (a machine's speed_ki_Nm): an integrated-velocity actuator twin
# adds on the drum hinge beside the spin servo (twin.model.drive_loop), by this name.
SPIN_INTEGRAL = "twin_spin_integral"

SPRINGS = ("spring1", "spring2")
DAMPERS = ("damper1", "damper2")
ELEMENTS = SPRINGS + DAMPERS

# Sensors (sensordata slices are looked up by these names; twin adds any the model lacks).
SENSOR_TUB_POS = "tub_pos"
SENSOR_TUB_VEL = "tub_vel"
SENSOR_TUB_ACC = "tub_acc"
SENSOR_DRUM_ANGLE = "drum_angle"
SENSOR_DRUM_SPEED = "drum_speed"
SENSOR_TUB_QUAT = "tub_quat"
SENSOR_CABINET_POS = "cabinet_pos"
SENSOR_CABINET_QUAT = "cabinet_quat"
SENSOR_CABINET_COM = "cabinet_com"

# MuJoCo integrators by the name twin's options use (twin.model.twin_model maps them to mjtIntegrator).
INTEGRATORS = ("euler", "rk4", "implicit", "implicitfast")

# Machine parameters and the design, stored in the MJCF as <custom><numeric>.
NUMERIC_MACHINE_MASS = "machine_mass_kg"
NUMERIC_FRICTION = "friction"
NUMERIC_DESIGN = "design"
