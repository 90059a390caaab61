"""The constrained map of METHOD §4 (FM² speed map): F = min(D̂ / alpha, 1), 0 on obstacles.

Pure. ``D`` is the chart's exact Euclidean distance map (cells to the nearest obstacle cell);
``D̂ = D / d_ref`` where ``d_ref`` is max(D) (what FM² does, the default) or a fixed reference
distance in metres converted to cells. alpha = 0 means the plain grid map: speed 1 on every free
cell. The marcher (fmstar.py) evaluates the same formula lazily, cell by cell, as
``F = min(D * gain, 1)`` with ``gain = 1 / (alpha * d_ref)``; ``gain`` is that number.
"""

from __future__ import annotations

import math

import numpy as np

NORMALISATIONS = ("max", "fixed_m")


def reference_distance_cells(distance: np.ndarray, normalisation: str = "max",
                             ref_m: float = 0.0, cell_m: float = 1.0) -> float:
    """d_ref of D̂ = D / d_ref, cells: max(D) (FM², paper [9]) or ``ref_m`` metres."""
    if normalisation == "max":
        return float(distance.max())
    if normalisation == "fixed_m":
        if not ref_m > 0:
            raise ValueError("a fixed reference distance must be positive metres")
        return ref_m / cell_m
    raise ValueError(f"unknown normalisation {normalisation!r}; one of {NORMALISATIONS}")


def gain(alpha: float, d_ref_cells: float) -> float:
    """gain of F = min(D * gain, 1): 1 / (alpha * d_ref); inf for alpha = 0 (plain grid)."""
    if alpha < 0 or not math.isfinite(alpha):
        raise ValueError("alpha must be finite and non-negative")
    if alpha == 0 or d_ref_cells <= 0:
        return math.inf
    return 1.0 / (alpha * d_ref_cells)


def speed_map(distance: np.ndarray, alpha: float, d_ref_cells: float) -> np.ndarray:
    """The full speed map F (float64), e.g. for scikit-fmm or for display."""
    g = gain(alpha, d_ref_cells)
    free = distance > 0
    if math.isinf(g):
        return free.astype(np.float64)
    return np.where(free, np.minimum(distance * g, 1.0), 0.0)  # F = min(D̂/α, 1), §4


def slow_band_cells(alpha: float, d_ref_cells: float) -> float:
    """Width of the band where F < 1: cells closer to land than alpha * d_ref."""
    return alpha * d_ref_cells


def pool_min(distance: np.ndarray, max_side: int = 512) -> tuple[np.ndarray, int]:
    """D block-downsampled by the integer factor k that makes its larger side at most
    ``max_side``, each block keeping its smallest distance (so a block with land is land);
    (pooled, k). Once per chart: previews for any alpha are then cheap."""
    h, w = distance.shape
    k = max(1, math.ceil(max(h, w) / max_side))
    if k == 1:
        return distance, 1
    hk, wk = math.ceil(h / k), math.ceil(w / k)
    pad = np.pad(distance, ((0, hk * k - h), (0, wk * k - w)), mode="edge")
    return pad.reshape(hk, k, wk, k).min(axis=(1, 3)), k  # distances stay in full-map cells


def preview(distance: np.ndarray, alpha: float, d_ref_cells: float,
            max_side: int = 512, pooled: tuple[np.ndarray, int] | None = None
            ) -> tuple[np.ndarray, int]:
    """An 8-bit image of F (0 obstacle, 255 full speed), downsampled as ``pool_min`` (or from
    its precomputed result ``pooled``); (image, factor)."""
    dmin, k = pooled or pool_min(distance, max_side)
    return np.round(speed_map(dmin, alpha, d_ref_cells) * 255).astype(np.uint8), k
