"""The one obstacle type of the companion: a vertical cylinder standing on the ground.

The mission loader (``obstacles:``, and the point obstacles of an imported field), the APF
guidance, the coverage planner and the report all use :class:`Obstacle`; nothing converts
between obstacle records any more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Obstacle:
    """A vertical cylinder (tree, pole) on the ground, in the mission ENU frame.

    ``center_enu_m``: axis position (x, y) [m]; ``radius_m`` [m]; ``height_m``: top above
    the ground [m] (inf: unknown, as tall as it matters); ``influence_distance_m``: the APF
    influence distance rho0 from the surface [m] (0: not used by the APF, which rejects
    it); ``id``: the mission's name of it ("" when it has none).
    """

    center_enu_m: tuple[float, float]
    radius_m: float
    height_m: float = math.inf
    influence_distance_m: float = 0.0
    id: str = ""
