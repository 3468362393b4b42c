"""The pilot-path test on constructed maps, its certificates against fresh searches, and the corridor."""

from __future__ import annotations

import numpy as np
import pytest

from common.envs.maccsp import pathfind
from common.envs.maccsp.config import MaccspConfig
from common.envs.maccsp.pathfind import PathTester

WALL_XY = np.array([[0.0, -16.0], [0.0, 0.0], [0.0, 16.0]])


def make_tester(slack_km: float = 1.0) -> PathTester:
    cfg = MaccspConfig()
    return PathTester(cfg.map_width_km, cfg.map_height_km, cfg.grid_cell_km, cfg.path_margin_km,
                      cfg.pilot_start_km, cfg.target_km, cfg.strike_radius_km, slack_km)


def is_open(xy: np.ndarray, r: list[float]) -> bool:
    t = make_tester(slack_km=0.0)
    t.reset(xy)
    return t.is_open(np.array(r))


def test_open_field_and_full_wall() -> None:
    assert is_open(np.array([[0.0, 0.0]]), [0.0])
    assert not is_open(WALL_XY, [10.0, 9.0, 10.0])  # +-16 + 10 reaches both map edges, discs overlap


def test_wall_with_a_gap() -> None:
    assert is_open(WALL_XY, [10.0, 2.0, 10.0])  # gap from 2.5 to 5.5 km around y = 0 (margins 0.5)
    assert is_open(WALL_XY, [10.0, 9.0, 7.0])  # the top disc no longer reaches the map edge
    assert not is_open(WALL_XY, [10.0, 5.5, 10.0])  # 5.5 + 0.5 + 10 + 0.5 > 16: still closed


def test_goal_covered_or_start_enclosed() -> None:
    assert not is_open(np.array([[30.0, 0.0]]), [4.6])  # every point within 4 km of the target is covered
    assert is_open(np.array([[30.0, 0.0]]), [3.0])
    # eight discs on a circle of 8 km round the pilot, 6.1 km apart (the map's left edge closes the rest)
    ring = np.array([[-38 + 8 * np.cos(a), 8 * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 9)[:-1]])
    assert not is_open(ring, [3.5] * 8)  # the pilot is fenced in
    assert is_open(ring, [1.0] * 8)


def test_default_scene_is_blocked_until_jammed() -> None:
    cfg = MaccspConfig()
    t = make_tester()
    t.reset(np.array(cfg.radar_xy_km))
    r = np.array(cfg.radar_range_km)
    assert not t.is_open(r)
    r[[1, 2, 5]] *= 0.2
    assert t.is_open(r)


@pytest.mark.parametrize(("slack", "step_km"), [(0.0, 0.6), (1.0, 0.6), (1.0, 0.15), (3.0, 0.3)])
def test_certificates_agree_with_fresh_searches(slack: float, step_km: float) -> None:
    rng = np.random.default_rng(0)
    cfg = MaccspConfig()
    xy = np.array(cfg.radar_xy_km)
    r_max = np.array(cfg.radar_range_km)
    cached = make_tester(slack)
    cached.reset(xy)
    r = r_max.copy()
    answers = []
    for _ in range(400):
        # random walk of the radii between 20% and 100% of their maxima (both directions)
        r = np.clip(r + rng.normal(0.0, step_km, r.shape), 0.2 * r_max, r_max)
        got = cached.is_open(r)
        assert got == is_open(xy, list(r))
        answers.append(got)
    assert 0 < sum(answers) < len(answers)  # both outcomes were exercised
    assert cached.searches < 400  # and the certificates did skip searches (two searches count twice)


def test_corridor_stays_outside_every_disc() -> None:
    t = make_tester()
    t.reset(WALL_XY)
    r = np.array([10.0, 2.0, 10.0])
    path = t.corridor(r)
    assert path is not None
    assert np.linalg.norm(path[0] - np.array([-38.0, 0.0])) < 1.0
    assert np.linalg.norm(path[-1] - np.array([30.0, 0.0])) <= 4.0
    frac = np.linspace(0, 1, 50)[:, None]
    seg = np.concatenate([a + frac * (b - a) for a, b in zip(path[:-1], path[1:], strict=True)])
    d = np.linalg.norm(seg[:, None, :] - WALL_XY[None], axis=2)
    assert np.all(d > r[None, :])
    assert t.corridor(np.array([10.0, 9.0, 10.0])) is None


def test_numpy_flood_matches_labelling(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(1)
    free = rng.random((50, 80)) > 0.35
    free[25, 2] = True
    with_scipy = pathfind.start_component(free, (25, 2))
    monkeypatch.setattr(pathfind, "_label", None)
    np.testing.assert_array_equal(pathfind.start_component(free, (25, 2)), with_scipy)
