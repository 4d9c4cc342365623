"""Physical constants and unit conversions the whole twin shares (each defined here only)."""

import math

GRAVITY = 9.81  # m/s^2: the machine's weight on its feet, and the gravity a run switches on where the model has none
RPM = 2.0 * math.pi / 60.0  # rad/s per rpm: speed_rad_s = rpm * RPM, rpm = speed_rad_s / RPM


def rpm_of(speed_rad_s):
    """Revolutions per minute of an angular speed in rad/s (a float or an array)."""
    return speed_rad_s * 60 / (2 * math.pi)
