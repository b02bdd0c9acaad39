"""Screening verdicts against an independent geometry library (shapely), box pair by box pair and
step by step on random scenes."""
import numpy as np
import pytest
from shapely.geometry import Polygon

from cogad.safety.screening import screen

from tests.safety.scenes import dense_from_poses, tracks_from_poses


def _polygon(x, y, yaw, length, width):
    c, s = np.cos(yaw), np.sin(yaw)
    pts = [(x + c * dx - s * dy, y + s * dx + c * dy)
           for dx, dy in ((length / 2, width / 2), (-length / 2, width / 2), (-length / 2, -width / 2), (length / 2, -width / 2))]
    return Polygon(pts)


def test_thousands_of_random_box_pairs_agree_with_shapely():
    rng = np.random.default_rng(0)
    pairs = 3000
    ego_l, ego_w = 4.8, 2.0
    # pair k lives 1 km from pair k+1, so screening can only ever pair candidate k with track k
    base = np.arange(pairs) * 1000.0
    ego_xy = np.zeros((pairs, 2, 2))
    ego_xy[:, :, 0] = base[:, None]
    ego_yaw = np.zeros((pairs, 2))
    ego_yaw[:, 1] = rng.uniform(-np.pi, np.pi, pairs)
    offset = rng.uniform(-7, 7, (pairs, 2))
    agent_xy = np.repeat((np.c_[base, np.zeros(pairs)] + offset)[:, None], 2, 1)
    agent_yaw = np.repeat(rng.uniform(-np.pi, np.pi, pairs)[:, None], 2, 1)
    length, width = rng.uniform(1, 8, pairs), rng.uniform(0.5, 3, pairs)
    result = screen(dense_from_poses(ego_xy, ego_yaw), tracks_from_poses(agent_xy, agent_yaw, length, width), ego_l, ego_w)
    truth = np.array([_polygon(base[k], 0, ego_yaw[k, 1], ego_l, ego_w).intersects(
        _polygon(*agent_xy[k, 1], agent_yaw[k, 1], length[k], width[k])) for k in range(pairs)])
    assert 0.2 < truth.mean() < 0.8  # the sample holds both verdicts in number
    assert np.array_equal(result.collides, truth)
    # clearance: exact where FCL measured it, never more than the true distance
    for k in np.flatnonzero(~truth)[:300]:
        d = _polygon(base[k], 0, ego_yaw[k, 1], ego_l, ego_w).distance(_polygon(*agent_xy[k, 1], agent_yaw[k, 1], length[k], width[k]))
        if d < 2.0:
            assert result.min_clearance_m[k] == pytest.approx(d, abs=1e-3)


@pytest.mark.parametrize("seed", range(4))
def test_random_scenes_agree_with_shapely_at_every_step(seed):
    rng = np.random.default_rng(100 + seed)
    n, m, steps, dt = 25, 8, 30, 0.1
    t = np.arange(steps + 1) * dt
    speeds = rng.uniform(0, 25, n)
    lateral = rng.uniform(-4, 4, n)
    blend = 0.5 - 0.5 * np.cos(np.pi * t / t[-1])
    ego_xy = np.stack([speeds[:, None] * t, lateral[:, None] * blend], -1)
    ego_yaw = np.arctan2(np.gradient(ego_xy[..., 1], dt, axis=1), np.maximum(np.gradient(ego_xy[..., 0], dt, axis=1), 1e-3))
    start = np.c_[rng.uniform(-20, 100, 4 * m), rng.uniform(-9, 9, 4 * m)]
    start = start[(np.abs(start[:, 0]) > 8) | (np.abs(start[:, 1]) > 3)][:m]  # nobody on the ego now
    vel = np.c_[rng.uniform(-5, 25, m), rng.uniform(-1, 1, m)]
    agent_xy = start[:, None] + vel[:, None] * t[None, :, None]
    agent_yaw = np.repeat(np.arctan2(vel[:, 1], vel[:, 0])[:, None], steps + 1, 1)
    length, width = rng.uniform(4, 6, m), rng.uniform(1.8, 2.2, m)
    ego_l, ego_w = 5.6, 2.6
    result = screen(dense_from_poses(ego_xy, ego_yaw), tracks_from_poses(agent_xy, agent_yaw, length, width), ego_l, ego_w)
    hits = np.zeros((n, m, steps + 1), bool)
    for i in range(n):
        for s in range(1, steps + 1):
            ego_poly = _polygon(*ego_xy[i, s], ego_yaw[i, s], ego_l, ego_w)
            for j in range(m):
                hits[i, j, s] = ego_poly.intersects(_polygon(*agent_xy[j, s], agent_yaw[j, s], length[j], width[j]))
    truth = hits.any((1, 2))
    assert truth.any() and not truth.all()
    assert np.array_equal(result.collides, truth)
    first = np.where(truth, hits.any(1).argmax(1) * dt, np.inf)
    assert np.allclose(result.first_collision_s, first)
    # the agent reported is one that is hit at that first step
    for i in np.flatnonzero(truth):
        assert hits[i, result.hit_agent[i], int(round(first[i] / dt))]
