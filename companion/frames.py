"""The frame conversions of the companion, re-exported from :mod:`flightcore.frames`.

The sim_bridge plant shares them: one definition of ENU/NED, FLU/FRD and the quaternion
conventions.
"""

from flightcore.frames import *  # noqa: F403 - the whole public API of flightcore.frames
from flightcore.frames import __all__  # noqa: F401
