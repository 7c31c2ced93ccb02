"""What the controller knows of the world before it starts: the stand's pick places and the cans' sizes.

The experiment gives it to the strategy (:func:`mobitasc.experiments.episode.knowledge_of` builds
it from the scenario's scene settings), so that the strategy never reads the simulator's
configuration. The cans stand in a row along the stand's x axis, ``can_spacing`` apart, centred
on the stand; their radius and height are known only as ranges (each episode draws its own).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mobitasc.errors import ScenarioError
from mobitasc.fields import bounded, check_fields


@dataclasses.dataclass(frozen=True)
class WorldKnowledge:
    stand_center: tuple[float, float] = bounded(
        (0.28, 0.60), -1.0, 1.0, "m", "the stand's top centre (x, y), arm base frame"
    )
    stand_top: float = bounded(0.05, -0.3, 0.3, "m", "the stand's top height, arm base frame")
    can_count: int = bounded(3, 1, 6, "", "cans in a row on the stand", integer=True)
    can_spacing: float = bounded(0.09, 0.0, 1.0, "m", "between the cans' centres on the stand", low_open=True)
    can_radius_range: tuple[float, float] = bounded(
        (0.030, 0.040), 0.0, 0.1, "m", "the cans' radius, least and most", low_open=True
    )
    can_height_range: tuple[float, float] = bounded(
        (0.09, 0.13), 0.0, 0.5, "m", "the cans' height, least and most", low_open=True
    )

    def __post_init__(self):
        check_fields(self, "knowledge", ScenarioError)
        for name in ("can_radius_range", "can_height_range"):
            low, high = getattr(self, name)
            if low > high:
                raise ScenarioError(f"knowledge.{name}: {(low, high)!r} must be (least, most)")

    @property
    def radius_max(self) -> float:
        return self.can_radius_range[1]

    @property
    def pick_places(self) -> list[np.ndarray]:
        """Each can's top centre where it stands (arm base frame: the pick task's f1), in can order."""
        (x, y), count = self.stand_center, self.can_count
        return [np.array([x + (i - 0.5 * (count - 1)) * self.can_spacing, y, self.stand_top]) for i in range(count)]
