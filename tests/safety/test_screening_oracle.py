"""Screening verdicts against an independent geometry library (shapely): box pair by box pair, and
on random moving scenes at 0.01 s sub-steps between the 0.1 s samples (the claim: no overlap at any
instant is missed); clearances against shapely's exact distances."""
import fcl
import numpy as np
import pytest
from shapely.geometry import Polygon

from cogad.safety.screening import (ROTATION_TOLERANCE_M, AgentTracks, box_distance, likeliest_tracks, screen,
                                     step_clearance, swept_bounds, swept_overlap)
from cogad.safety.scoring import in_lane_ahead

from tests.safety.scenes import dense_from_poses, tracks_from_poses

SUBSTEPS = 10  # the oracle looks every 0.01 s


def _polygon(x, y, yaw, length, width):
    c, s = np.cos(yaw), np.sin(yaw)
    pts = [(x + c * dx - s * dy, y + s * dx + c * dy)
           for dx, dy in ((length / 2, width / 2), (-length / 2, width / 2), (-length / 2, -width / 2), (length / 2, -width / 2))]
    return Polygon(pts)


def test_thousands_of_random_box_pairs_agree_with_shapely():
    rng = np.random.default_rng(0)
    pairs = 3000
    ego_l, ego_w = 4.8, 2.0
    # pair k lives 1 km from pair k+1, so screening can only ever pair candidate k with track k;
    # nothing moves, so the interval's verdict is the pose's
    base = np.arange(pairs) * 1000.0
    ego_xy = np.zeros((pairs, 2, 2))
    ego_xy[:, :, 0] = base[:, None]
    ego_yaw = np.repeat(rng.uniform(-np.pi, np.pi, pairs)[:, None], 2, 1)
    offset = rng.uniform(-7, 7, (pairs, 2))
    agent_xy = np.repeat((np.c_[base, np.zeros(pairs)] + offset)[:, None], 2, 1)
    agent_yaw = np.repeat(rng.uniform(-np.pi, np.pi, pairs)[:, None], 2, 1)
    length, width = rng.uniform(1, 8, pairs), rng.uniform(0.5, 3, pairs)
    result = screen(dense_from_poses(ego_xy, ego_yaw), tracks_from_poses(agent_xy, agent_yaw, length, width), ego_l, ego_w)
    polygons = [(_polygon(base[k], 0, ego_yaw[k, 1], ego_l, ego_w), _polygon(*agent_xy[k, 1], agent_yaw[k, 1], length[k], width[k]))
                for k in range(pairs)]
    truth = np.array([a.intersects(b) for a, b in polygons])
    assert 0.2 < truth.mean() < 0.8  # the sample holds both verdicts in number
    assert np.array_equal(result.collides, truth)
    # clearance: the exact distance wherever it is within the near distance, never more
    for k in np.flatnonzero(~truth):
        d = polygons[k][0].distance(polygons[k][1])
        if d < 2.0:
            assert result.min_clearance_m[k] == pytest.approx(d, abs=1e-9)


def test_box_distance_agrees_with_shapely_and_fcl():
    rng = np.random.default_rng(1)
    k = 500
    a, b = rng.uniform(-6, 6, (k, 2)), rng.uniform(-6, 6, (k, 2))
    ya, yb = rng.uniform(-np.pi, np.pi, k), rng.uniform(-np.pi, np.pi, k)
    la, wa, lb, wb = rng.uniform(1, 16, k), rng.uniform(0.3, 3, k), rng.uniform(0.2, 16, k), rng.uniform(0.2, 3, k)
    ours = box_distance(a, ya, la, wa, b, yb, lb, wb)
    request = fcl.DistanceRequest()
    for i in range(k):
        pa, pb = _polygon(*a[i], ya[i], la[i], wa[i]), _polygon(*b[i], yb[i], lb[i], wb[i])
        assert ours[i] == pytest.approx(pa.distance(pb), abs=1e-9)
        if ours[i] > 1e-3:
            oa = fcl.CollisionObject(fcl.Box(la[i], wa[i], 1.0), fcl.Transform(
                np.array([np.cos(ya[i] / 2), 0, 0, np.sin(ya[i] / 2)]), np.r_[a[i], 0.0]))
            ob = fcl.CollisionObject(fcl.Box(lb[i], wb[i], 1.0), fcl.Transform(
                np.array([np.cos(yb[i] / 2), 0, 0, np.sin(yb[i] / 2)]), np.r_[b[i], 0.0]))
            assert ours[i] == pytest.approx(fcl.distance(oa, ob, request, fcl.DistanceResult()), abs=1e-6)


def test_the_long_agent_beside_the_path_is_as_close_as_it_really_is():
    # ego at 10 m/s for 3 s, a static 16 x 2.5 m agent at (15, 3.5) turned 0.2 rad toward the road:
    # the circles are closest at 1.5 s, the boxes near its rear corner a second earlier, so a
    # clearance taken at the circles' nearest step over-estimates it
    t = np.arange(31) * 0.1
    ego_xy = np.stack([10 * t, np.zeros(31)], -1)[None]
    result = screen(dense_from_poses(ego_xy, np.zeros((1, 31))),
                    tracks_from_poses(np.tile([15.0, 3.5], (1, 31, 1)), np.full((1, 31), 0.2), [16.0], [2.5]), 5.0, 2.0)
    gaps = [_polygon(10 * s, 0, 0, 5.0, 2.0).distance(_polygon(15, 3.5, 0.2, 16, 2.5)) for s in t[1:]]
    assert result.min_clearance_m[0] == pytest.approx(min(gaps), abs=1e-9)
    assert min(gaps) < gaps[14] - 0.1  # the step of the circles' closest approach is not the nearest


def test_the_clearance_at_each_step_is_shapelys_wherever_an_agent_is_within_reach():
    # one path weaving through 12 agents of every size and heading: at each sample the distance to
    # the nearest agent is shapely's exact one wherever it is below `within`, at least `within`
    # elsewhere (refinement's corridor reads only what is below)
    rng = np.random.default_rng(7)
    t = np.arange(31) * 0.1
    ego_xy = np.stack([12 * t, 1.5 * np.sin(t)], -1)[None]
    ego_yaw = np.arctan2(1.5 * np.cos(t), 12.0)[None]
    m = 12
    xy = np.stack([rng.uniform(-5, 45, m), rng.uniform(-10, 10, m)], -1)[:, None] + rng.uniform(-1, 1, (m, 1, 2)) * t[None, :, None]
    yaw = rng.uniform(-np.pi, np.pi, m)[:, None] + 0.1 * t[None]
    length, width = rng.uniform(0.3, 16, m), rng.uniform(0.3, 3, m)
    within = 3.0
    ours = step_clearance(dense_from_poses(ego_xy, ego_yaw), tracks_from_poses(xy, yaw, length, width), 5.0, 2.0, within)
    truth = np.array([min(_polygon(*ego_xy[0, k], ego_yaw[0, k], 5.0, 2.0).distance(_polygon(*xy[j, k], yaw[j, k], length[j], width[j]))
                          for j in range(m)) for k in range(1, 31)])
    assert 5 < (truth < within).sum() < 30  # both kinds of step are in the sample
    near = truth < within
    assert ours[near] == pytest.approx(truth[near], abs=1e-9)
    assert np.all(ours[~near] >= within)


def _interpolate(xy, yaw, s, j):
    """Pose at sample s + j / SUBSTEPS (linear, as the hand-off and the forecasts move)."""
    f = j / SUBSTEPS
    return xy[..., s, :] * (1 - f) + xy[..., s + 1, :] * f, yaw[..., s] * (1 - f) + yaw[..., s + 1] * f


@pytest.mark.parametrize("seed", range(4))
def test_random_moving_scenes_miss_no_overlap_at_any_instant(seed):
    rng = np.random.default_rng(100 + seed)
    n, m, steps, dt = 20, 10, 30, 0.1
    t = np.arange(steps + 1) * dt
    speeds = rng.uniform(0, 25, n)
    lateral = rng.uniform(-4, 4, n)
    blend = 0.5 - 0.5 * np.cos(np.pi * t / t[-1])
    ego_xy = np.stack([speeds[:, None] * t, lateral[:, None] * blend], -1)
    ego_yaw = np.arctan2(np.gradient(ego_xy[..., 1], dt, axis=1), np.maximum(np.gradient(ego_xy[..., 0], dt, axis=1), 1e-3))
    start = np.c_[rng.uniform(-20, 100, 4 * m), rng.uniform(-30, 30, 4 * m)]
    start = start[(np.abs(start[:, 0]) > 8) | (np.abs(start[:, 1]) > 3)][:m]  # nobody on the ego now
    # cars and small fast objects, some crossing the road: the ones that tunnel between samples
    vel = np.c_[rng.uniform(-30, 30, m), rng.uniform(-30, 30, m)]
    agent_xy = start[:, None] + vel[:, None] * t[None, :, None]
    turn = rng.uniform(-0.5, 0.5, m)
    agent_yaw = np.arctan2(vel[:, 1], vel[:, 0])[:, None] + turn[:, None] * t[None]
    small = rng.uniform(size=m) < 0.5
    length = np.where(small, rng.uniform(0.2, 0.5, m), rng.uniform(4, 6, m))
    width = np.where(small, rng.uniform(0.2, 0.5, m), rng.uniform(1.8, 2.2, m))
    ego_l, ego_w = 5.6, 2.6
    result = screen(dense_from_poses(ego_xy, ego_yaw), tracks_from_poses(agent_xy, agent_yaw, length, width), ego_l, ego_w)
    hit = np.zeros(n, bool)
    first = np.full(n, np.inf)
    nearest = np.full(n, np.inf)  # the oracle's least distance, to judge the conservative verdicts
    between_only = 0
    for i in range(n):
        for s in range(steps):
            for j in range(SUBSTEPS + 1):
                exy, eyaw = _interpolate(ego_xy[i], ego_yaw[i], s, j)
                axy, ayaw = _interpolate(agent_xy, agent_yaw, s, j)
                ego_poly = _polygon(*exy, eyaw, ego_l, ego_w)
                for a in range(m):
                    d = ego_poly.distance(_polygon(*axy[a], ayaw[a], length[a], width[a]))
                    nearest[i] = min(nearest[i], d)
                    if d == 0.0 and not hit[i]:
                        hit[i], first[i] = True, (s + j / SUBSTEPS) * dt
                        between_only += 0 < j < SUBSTEPS
    assert hit.any() and not hit.all()
    # no false negative; a verdict the oracle does not share is within the rotation growth
    assert not (hit & ~result.collides).any()
    extra = result.collides & ~hit
    assert np.all(nearest[extra] < 2 * ROTATION_TOLERANCE_M), nearest[extra]
    # the first contact is found no later than the oracle's sub-step sees it, and earlier only by the
    # sub-step and the few centimetres a turning box is grown by
    assert np.all(result.first_collision_s[hit] <= first[hit] + 1e-9)
    assert np.all(result.first_collision_s[hit] >= first[hit] - 0.05)


def test_a_small_fast_object_between_samples_is_a_collision():
    # straight(20): at t = 1.05 s the ego is at x = 21 m, where a 0.3 x 0.3 m object crosses the road
    # at 34 m/s; at 1.0 s and 1.1 s it is 1.7 m to either side, beyond the ego's half width
    t = np.arange(31) * 0.1
    ego_xy = np.stack([20 * t, np.zeros(31)], -1)[None]
    agent_xy = np.stack([np.full(31, 21.0), -34.0 * (t - 1.05)], -1)[None]
    result = screen(dense_from_poses(ego_xy, np.zeros((1, 31))),
                    tracks_from_poses(agent_xy, np.full((1, 31), -np.pi / 2), [0.3], [0.3]), 5.0, 2.0)
    assert result.collides[0]
    assert 1.0 < result.first_collision_s[0] < 1.05


def test_swept_overlap_is_exact_for_translations():
    # a unit box passing a unit box at a lateral offset of exactly 1 m (touching) and 1.01 m (not)
    a = np.zeros((2, 2))
    b0, b1 = np.array([[-5.0, 1.0], [-5.0, 1.01]]), np.array([[5.0, 1.0], [5.0, 1.01]])
    z = np.zeros(2)
    hit, first, last = swept_overlap(a, a, z, z, 1.0, 1.0, b0, b1, z, z, np.ones(2), np.ones(2))
    assert hit.tolist() == [True, False]
    assert first[0] == pytest.approx(0.4) and last[0] == pytest.approx(0.6)


def test_swept_bounds_hold_a_moving_turning_box_at_every_instant():
    # random boxes moving and turning by up to a radian a step: every corner at 0.01 s sub-steps lies
    # inside the interval's bounds (the test fails without the turn term: the box's corners swing out
    # mid-turn), and a box that only translates is held exactly
    rng = np.random.default_rng(7)
    boxes, steps = 200, 4
    xy = rng.uniform(-20, 20, (boxes, steps + 1, 2))
    yaw = np.cumsum(rng.uniform(-1.0, 1.0, (boxes, steps + 1)), axis=1)
    length, width = rng.uniform(0.2, 16.0, boxes), rng.uniform(0.2, 3.0, boxes)
    lo, hi = swept_bounds(xy, yaw, length[:, None], width[:, None])
    assert lo.shape == hi.shape == (boxes, steps, 2)
    for f in np.linspace(0.0, 1.0, SUBSTEPS + 1):
        centre = xy[:, :-1] + (xy[:, 1:] - xy[:, :-1]) * f
        heading = yaw[:, :-1] + (yaw[:, 1:] - yaw[:, :-1]) * f
        for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            dx, dy = 0.5 * sx * length[:, None], 0.5 * sy * width[:, None]
            corner = np.stack([centre[..., 0] + np.cos(heading) * dx - np.sin(heading) * dy,
                               centre[..., 1] + np.sin(heading) * dx + np.cos(heading) * dy], -1)
            assert np.all(corner >= lo - 1e-9) and np.all(corner <= hi + 1e-9)
    # a box that only translates is held exactly: its bounds are its corners' extent
    still = np.zeros((1, 2))
    lo, hi = swept_bounds(np.array([[[0.0, 0.0], [10.0, 0.0]]]), still, np.array([[4.0]]), np.array([[2.0]]))
    assert lo[0, 0].tolist() == [-2.0, -1.0] and hi[0, 0].tolist() == [12.0, 1.0]


def test_the_score_clearance_looks_at_less_likely_modes_over_the_near_term_only():
    """One agent in the next lane with two modes: the likelier drives on beside the ego's path, the
    other drifts towards it from 1 s on. Over the whole plan the candidate comes within
    centimetres of the merging mode; the score's clearance, which looks at that mode over the first
    second only, is the room to the likelier one. Made the likelier, the merge counts all the way."""
    s1, dt = 31, 0.1
    t = np.arange(s1) * dt
    ego_xy = np.stack([20.0 * t, np.zeros(s1)], -1)[None]
    dense = dense_from_poses(ego_xy, np.zeros((1, s1)))
    beside = np.stack([20.0 * t, np.full(s1, 4.0)], -1)
    merging = np.stack([20.0 * t, 4.0 - np.clip(t - 1.0, 0.0, None) * (4.0 - 2.1) / 2.0], -1)
    for weights, expect_near_term in (((0.7, 0.3), True), ((0.3, 0.7), False)):
        tracks = AgentTracks(np.stack([beside, merging]), np.zeros((2, s1)), np.full(2, 5.0), np.full(2, 2.0),
                             np.zeros(2, int), np.arange(2), np.asarray(weights))
        assert likeliest_tracks(tracks).tolist() == [weights[0] > weights[1], weights[1] > weights[0]]
        result = screen(dense, tracks, 5.0, 2.0, 3.0, near_term_steps=10)
        assert not result.collides[0]
        assert result.min_clearance_m[0] == pytest.approx(0.1, abs=1e-6)
        assert screen(dense, tracks, 5.0, 2.0, 3.0).score_clearance_m[0] == result.min_clearance_m[0]
        if expect_near_term:
            assert result.score_clearance_m[0] == pytest.approx(2.0, abs=1e-6)  # the lane between them
        else:
            assert result.score_clearance_m[0] == result.min_clearance_m[0]


def test_every_mode_of_the_car_in_the_ego_lane_ahead_counts_over_the_whole_plan():
    """The score's clearance keeps every mode of the car the ego follows over the whole plan: behind a
    leader whose less likely mode brakes, the candidate that closes on that mode 2 s ahead scores the
    room left to it (as the layer judged before the near term: the hand-over at 19 m/s behind a car
    that then braked ended in a collision without it). The same car beside the ego's lane, or
    heading across it, counts over the near term only."""
    s1 = 31
    t = np.arange(s1) * 0.1
    dense = dense_from_poses(np.stack([19.0 * t, np.zeros(s1)], -1)[None], np.zeros((1, s1)))
    cruising = np.stack([15.0 + 19.0 * t, np.zeros(s1)], -1)
    braking = np.stack([15.0 + 19.0 * t - 0.5 * 2.8 * np.clip(t - 0.5, 0.0, None) ** 2, np.zeros(s1)], -1)

    def tracks(offset_y: float, yaw: float = 0.0) -> AgentTracks:
        xy = np.stack([cruising, braking]) + np.array([0.0, offset_y])
        return AgentTracks(xy, np.full((2, s1), yaw), np.full(2, 5.0), np.full(2, 2.0), np.zeros(2, int),
                           np.arange(2), np.array([0.7, 0.3]))

    lane = np.stack([np.linspace(0.0, 100.0, 21), np.zeros(21)], -1)
    leader = tracks(0.0)
    assert in_lane_ahead(leader, lane).all() and in_lane_ahead(leader, None).all()
    result = screen(dense, leader, 5.0, 2.0, 3.0, 10, in_lane_ahead(leader, lane))
    assert not result.collides[0] and result.min_clearance_m[0] < 2.0
    assert result.score_clearance_m[0] == result.min_clearance_m[0]
    assert screen(dense, leader, 5.0, 2.0, 3.0, 10).score_clearance_m[0] > 2.0  # not followed: near term only
    beside = tracks(4.0)
    crossing = tracks(0.0, yaw=1.5)
    for other in (beside, crossing):
        assert not in_lane_ahead(other, lane).any()
    behind = AgentTracks(leader.xy - np.array([40.0, 0.0]), leader.yaw, leader.length, leader.width, leader.agent,
                         leader.mode, leader.weight)
    assert not in_lane_ahead(behind, lane).any()
