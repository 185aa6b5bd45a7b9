import numpy as np
import pytest

from tea.core.geometry import keep_by_area, zone_fraction, zone_mask, zone_polygon


def zone_area(h: int, w: int, t_z: float = 0.32, b_z: float = 0.4, h_z: float = 0.1) -> float:
    """The trapezoid's analytic area in pixels: (top + bottom) / 2 * height."""
    return (t_z * w + b_z * w) / 2.0 * (h_z * h)


def test_zone_pixel_count_matches_analytic_area_at_paper_size():
    m = zone_mask(360, 640)
    analytic = zone_area(360, 640)  # (0.32*640 + 0.4*640)/2 * 36 = 8294.4
    assert analytic == pytest.approx(8294.4)
    assert abs(int(m.sum()) - analytic) / analytic < 0.01


@pytest.mark.parametrize("t_z,b_z,h_z", [(0.32, 0.4, 0.1), (0.2, 0.6, 0.3), (0.5, 0.5, 0.2)])
def test_zone_area_other_shapes(t_z, b_z, h_z):
    m = zone_mask(360, 640, t_z, b_z, h_z)
    a = zone_area(360, 640, t_z, b_z, h_z)
    assert abs(int(m.sum()) - a) / a < 0.02


def test_zone_is_centred_on_bottom_edge_and_trapezoidal():
    m = zone_mask(360, 640)
    rows = np.where(m.any(axis=1))[0]
    assert rows.max() == 359 and rows.min() == 360 - 36
    bottom = np.where(m[359])[0]
    top = np.where(m[rows.min()])[0]
    assert len(bottom) == pytest.approx(0.4 * 640, abs=2)
    assert len(top) == pytest.approx(0.32 * 640, abs=3)
    assert (bottom.min() + bottom.max()) / 2 == pytest.approx(319.5, abs=1)
    poly = zone_polygon(360, 640)
    assert poly[0].tolist() == [320 - 128, 360] and poly[3].tolist() == [320 - 102.4, 324]


def test_zone_mask_is_read_only_cache():
    m = zone_mask(360, 640)
    with pytest.raises(ValueError):
        m[0, 0] = True


def test_area_filter_boundary():
    h, w = 360, 640
    assert 0.02 * h * w == pytest.approx(4608.0)  # tau_a * h * w
    areas = [4607, 4608, 4609, 0, 100000]
    assert keep_by_area(areas, h, w, 0.02) == [1, 2, 4]  # "less than" tau_a*h*w is dropped; equal is kept


def test_zone_fraction():
    zone = zone_mask(360, 640)
    full = np.ones((360, 640), bool)
    assert zone_fraction(full, zone) == 1.0
    assert zone_fraction(~full, zone) == 0.0
    left = np.zeros((360, 640), bool)
    left[:, :320] = True
    assert zone_fraction(left, zone) == pytest.approx(0.5, abs=0.01)
