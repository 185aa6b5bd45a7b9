"""The "w/o segmentation" ablation: the alarming zone itself is the only mask."""

from __future__ import annotations

from typing import Annotated

import numpy as np

from tea.core.geometry import B_Z, H_Z, T_Z, zone_mask
from tea.core.params import RATIO
from tea.segment.base import SegmenterBase
from tea.core.types import Segment


class ZoneSegmenter(SegmenterBase):
    """One segment: the trapezoid Z = (t_z, b_z, h_z) of ``tea.core.geometry.zone_mask``, label ``"zone"``.

    Keep t_z/b_z/h_z equal to the alarm's zone, so the ablation's single mask is exactly Z.
    """

    name = "zone"
    version = 1

    def __init__(self, t_z: Annotated[float, RATIO] = T_Z, b_z: Annotated[float, RATIO] = B_Z,
                 h_z: Annotated[float, RATIO] = H_Z) -> None:
        self.t_z = float(t_z)
        self.b_z = float(b_z)
        self.h_z = float(h_z)

    def _segment(self, image: np.ndarray) -> list[Segment]:
        h, w = image.shape[:2]
        # copy: zone_mask returns a cached read-only array, callers may edit their masks
        return [Segment(mask=zone_mask(h, w, self.t_z, self.b_z, self.h_z).copy(), score=1.0, label="zone")]
