"""Physical constants and unit conversions, one of each for the whole product
(the firmware, and the simulator that must agree with it)."""
import math

#: gravity, m/s^2
G = 9.81
#: one degree in radians (config files speak degrees, the code radians)
DEG = math.pi / 180


def finite(*values: float) -> bool:
    """Every value is a finite number (a loop: cheaper than all() over a generator)."""
    for v in values:
        if not math.isfinite(v):
            return False
    return True
