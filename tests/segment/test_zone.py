import numpy as np

from tea.core.geometry import zone_mask
from tea.segment.base import Segmenter
from tea.segment.zone import ZoneSegmenter


def test_zone_is_the_only_mask():
    img = np.zeros((360, 640, 3), np.uint8)
    segs = ZoneSegmenter().segment(img)
    assert len(segs) == 1
    s = segs[0]
    assert s.mask.dtype == bool and s.mask.shape == (360, 640)
    assert np.array_equal(s.mask, zone_mask(360, 640, 0.32, 0.4, 0.1))
    assert s.label == "zone" and s.score == 1.0
    s.mask[0, 0] = True  # a private copy: editing it must not touch geometry's cached zone
    assert not zone_mask(360, 640)[0, 0]


def test_zone_params_and_key():
    img = np.zeros((100, 200, 3), np.uint8)
    seg = ZoneSegmenter(t_z=0.5, b_z=0.8, h_z=0.3)
    assert np.array_equal(seg.segment(img)[0].mask, zone_mask(100, 200, 0.5, 0.8, 0.3))
    assert seg.config_key() != ZoneSegmenter().config_key()
    assert ZoneSegmenter().config_key() == ZoneSegmenter(0.32, 0.4, 0.1).config_key()
    assert isinstance(seg, Segmenter)
