"""The constrained map of METHOD §4: F = min(D̂ / α, 1), and its preview image."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.planner import constrained_map as cm


def test_speed_formula() -> None:
    D = np.array([[0.0, 1.0, 5.0, 20.0, 100.0]])
    F = cm.speed_map(D, 0.1, 100.0)  # band: D < α·d_ref = 10 cells
    assert F.tolist() == [[0.0, 0.1, 0.5, 1.0, 1.0]]
    assert cm.speed_map(D, 0.0, 100.0).tolist() == [[0.0, 1.0, 1.0, 1.0, 1.0]]  # plain grid
    assert cm.gain(0.0, 100.0) == math.inf
    assert cm.gain(0.5, 100.0) == pytest.approx(0.02)
    assert cm.slow_band_cells(0.14, 334.4) == pytest.approx(46.8, abs=0.05)
    with pytest.raises(ValueError):
        cm.gain(-0.1, 1.0)


def test_reference_distance() -> None:
    D = np.array([[0.0, 3.0, 7.0]])
    assert cm.reference_distance_cells(D) == 7.0
    assert cm.reference_distance_cells(D, "fixed_m", 400.0, 4.0) == 100.0
    with pytest.raises(ValueError):
        cm.reference_distance_cells(D, "fixed_m", 0.0, 4.0)
    with pytest.raises(ValueError):
        cm.reference_distance_cells(D, "median")


def test_preview_keeps_land_when_downsampled(plymouth_500) -> None:
    D = plymouth_500.distance
    img, k = cm.preview(D, 0.14, D.max(), max_side=128)
    assert k == 4 and img.shape == (125, 125) and img.dtype == np.uint8
    # every block containing a land cell is black
    land_blocks = (plymouth_500.free == 0).reshape(125, 4, 125, 4).any(axis=(1, 3))
    assert (img[land_blocks] == 0).all() and (img[~land_blocks] > 0).all()
    full, k1 = cm.preview(D, 0.14, D.max(), max_side=512)
    assert k1 == 1 and np.array_equal(full > 0, plymouth_500.free > 0)


def test_pooled_preview_is_the_same(plymouth_500) -> None:
    D = plymouth_500.distance
    pooled = cm.pool_min(D, 128)
    for alpha in (0.0, 0.14, 0.8):
        a, k = cm.preview(D, alpha, D.max(), 128)
        b, kb = cm.preview(D, alpha, D.max(), 128, pooled)
        assert k == kb and np.array_equal(a, b)
