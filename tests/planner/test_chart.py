"""usv/chart.py directly: Otsu's grid against the chart's own water fraction, and the distance
map against a brute-force minimum over obstacle cells."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from usv import chart as chart_mod


def test_otsu_water_fraction_plymouth_500(plymouth_500, shared) -> None:
    sidecar = json.loads((shared / "data/plymouth/plymouth_500.json").read_text())
    free = plymouth_500.free
    assert free.dtype == np.uint8 and set(np.unique(free)) == {0, 1}
    # 0.8794 vs the sidecar's 0.8816: the sidecar counts every cell with a depth (the .npz's
    # non-NaN cells); the image renders the shallowest water (drying at low tide) almost as
    # light as land, and ~560 such cells (0.22 %) fall above Otsu's threshold: called land,
    # the safe side. No land cell is called water.
    assert abs(free.mean() - sidecar["water_fraction"]) < 0.005
    depth = np.load(shared / "data/plymouth/plymouth_500_depth.npz")["depth_m"]
    assert not (free.astype(bool) & ~np.isfinite(depth)).any()


def brute_force_distance(free: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(free == 0)
    gy, gx = np.mgrid[0:free.shape[0], 0:free.shape[1]]
    d2 = (gx[..., None] - xs) ** 2 + (gy[..., None] - ys) ** 2
    return np.sqrt(d2.min(axis=-1))


def test_distance_map_is_exact_euclidean() -> None:
    rng = np.random.default_rng(7)
    for shape, p_land in (((23, 31), 0.05), ((40, 17), 0.3), ((9, 9), 0.01)):
        free = (rng.random(shape) >= p_land).astype(np.uint8)
        free[0, 0] = 0  # at least one obstacle
        d = chart_mod.distance_map(free)
        assert d.shape == shape
        np.testing.assert_allclose(d, brute_force_distance(free), rtol=0, atol=1e-12)
        assert (d[free == 0] == 0).all()


def test_distance_map_without_obstacles_measures_to_the_edge() -> None:
    free = np.ones((6, 10), dtype=np.uint8)
    padded = np.pad(free, 1)  # a ring of land just outside the map
    want = brute_force_distance(padded)[1:-1, 1:-1]
    np.testing.assert_allclose(chart_mod.distance_map(free), want)
    assert (chart_mod.distance_map(np.zeros((3, 3), dtype=np.uint8)) == 0).all()


@pytest.mark.parametrize(("level", "water_is_dark", "water"),
                         [(60, True, True), (210, True, False), (210, False, True),
                          (60, False, False), (0, True, True), (255, False, True)])
def test_single_grey_level_follows_water_is_dark(level, water_is_dark, water, caplog) -> None:
    # Otsu's threshold is 0 on a uniform image: with water_is_dark every level > 0 was land
    sidecar = {"width": 12, "height": 8, "cell_m": 5.0, "center_lat": 50.0, "center_lon": -4.0,
               "water_is_dark": water_is_dark}
    with caplog.at_level(logging.WARNING, logger="usv.chart"):
        c = chart_mod.from_image("flat", np.full((8, 12), level, dtype=np.uint8), sidecar)
    assert c.free.shape == (8, 12) and c.free.dtype == np.uint8
    assert (c.free == int(water)).all()
    assert ("has no land" if water else "has no water") in caplog.text


def test_chart_with_land_logs_no_warning(caplog) -> None:
    img = np.full((8, 12), 60, dtype=np.uint8)
    img[2:4, 3:5] = 210
    sidecar = {"width": 12, "height": 8, "cell_m": 5.0, "center_lat": 50.0, "center_lon": -4.0}
    with caplog.at_level(logging.WARNING, logger="usv.chart"):
        c = chart_mod.from_image("island", img, sidecar)
    assert c.free.sum() == 12 * 8 - 4 and not caplog.text


def test_a_project_relative_chart_loads_from_any_directory(shared, tmp_path, monkeypatch) -> None:
    # scenarios/plymouth.toml says chart = "../shared/..."; usv up may run anywhere
    from usv import paths

    rel = "../shared/data/plymouth/plymouth_500.png"
    assert (paths.ROOT / "scenarios/plymouth.toml").is_file()  # ROOT is the repository
    # a repository with the shared data beside it, wherever the fixture found the data (it was
    # skipped when USV_SHARED_DIR pointed elsewhere, e.g. from a git worktree)
    (tmp_path / "repo").mkdir()
    (tmp_path / "shared").symlink_to(shared, target_is_directory=True)
    monkeypatch.setattr(paths, "ROOT", tmp_path / "repo")
    (tmp_path / "a" / "b").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "a" / "b")  # no ../shared from here
    assert chart_mod.load(rel).name == "plymouth_500"
