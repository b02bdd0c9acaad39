"""The road check's three rules (footprint, centre, and lane: the centre on the map's lanes), the
corridor kept on the road, the road judged over the planned horizon, and the simulator's
boundaries cut where lanes join across a painted line."""
import numpy as np
import pytest

from cogad.safety.config import SafetyConfig
from cogad.safety.densify import DenseTrajectories, from_positions
from cogad.safety.handoff import PlanStatus
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.road import RoadCheck, boundary_points, boundary_segments
from cogad.safety.types import Candidates, EgoState, RoadBoundaries, VehicleParams
from cogad.sim.road_map import MapClass, RoadMap, drivable_edges

from tests.safety.scenes import straight_candidates

VEHICLE = VehicleParams()


def _line(y: float, x0: float = -20.0, x1: float = 120.0, n: int = 60) -> np.ndarray:
    return np.stack([np.linspace(x0, x1, n), np.full(n, y)], -1)


def _one(waypoints: np.ndarray) -> Candidates:
    return Candidates(waypoints[None], np.ones(1), np.zeros(1, int), np.zeros(1, int))


def _path(y_of_x, speed=10.0, seconds=3.0, dt=0.1):
    t = np.arange(0.0, seconds + 1e-9, dt)
    x = speed * t
    return from_positions(t, np.stack([x, y_of_x(x)], -1)[None])


def test_segments_follow_each_line_and_break_at_gaps():
    lines = np.array([[[0, 0], [1, 0], [np.nan, np.nan], [3, 0], [4, 0]]], float)
    segments = boundary_segments(RoadBoundaries(lines))
    length = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=-1)
    assert length.max() <= 0.25 + 1e-9
    # nothing bridges the gap between x = 1 and x = 3
    assert not ((segments[:, 0, 0] < 2) & (segments[:, 1, 0] > 2)).any()
    assert len(boundary_points(RoadBoundaries(lines))) == 10


def test_centre_rule_sees_the_centre_cross_between_samples_and_ignores_an_overhanging_corner():
    line = RoadBoundaries(_line(1.5)[None])
    footprint = RoadCheck.of(line, "footprint", VEHICLE.length, VEHICLE.width)
    centre = RoadCheck.of(line, "centre", VEHICLE.length, VEHICLE.width)
    # 0.8 m to the side of a line at 1.5 m: the box (1 m half width) overhangs it, the centre does not
    overhang = _path(lambda x: np.full_like(x, 0.8))
    assert np.isfinite(footprint.first_exit(overhang)[0])
    assert np.isinf(centre.first_exit(overhang)[0])
    # a steep crossing at 10 m/s and 1 s samples (the line lies between two samples)
    coarse = from_positions(np.arange(0.0, 3.01, 1.0), np.array([[[0, 0], [10, 1.0], [20, 2.0], [30, 3.0]]], float))
    assert centre.first_exit(coarse)[0] == pytest.approx(2.0)
    assert centre.room(np.array([[0.0, 0.5]]))[0] == pytest.approx(1.0, abs=0.01)
    assert footprint.room(np.array([[0.0, 0.5]]))[0] == pytest.approx(0.0, abs=0.01)
    with pytest.raises(ValueError, match="road_check"):
        RoadCheck.of(line, "wheels", VEHICLE.length, VEHICLE.width)
    with pytest.raises(ValueError, match="road_check"):
        SafetyConfig(road_check="wheels").validate()


def test_the_road_is_judged_over_the_planned_horizon_not_the_straight_extrapolation_past_it():
    # a line across the road at x = 75 m: 3 s at 20 m/s end at 60 m, the 5 s hand-off reaches 100 m
    # only by running straight on
    across = np.stack([np.full(30, 75.0), np.linspace(-15, 15, 30)], -1)[None]
    layer = SafetyLayer(VEHICLE, SafetyConfig(time_budget_s=0.0, road_check="centre"))
    traj = layer.plan(_one(straight_candidates([20.0])[0]), EgoState(speed=20.0), None, RoadBoundaries(across))
    assert traj.status == PlanStatus.REFINED_NOMINAL, traj.reasons
    # the same line inside the horizon (x = 45 m) is refused
    across[..., 0] = 45.0
    layer.reset()
    traj = layer.plan(_one(straight_candidates([20.0])[0]), EgoState(speed=20.0), None, RoadBoundaries(across))
    assert traj.status == PlanStatus.FALLBACK and traj.verdicts[0].verdict == "off_road"


def test_smoothing_keeps_a_candidate_that_skirts_a_boundary_on_the_road():
    # a lane change whose end runs 0.35 m inside a boundary (centre rule): the 1 m corridor would let
    # the smoother cut across it; kept to the road's room it does not
    wp = straight_candidates([15.0])[0].copy()
    wp[:, 1] = [0.3, 1.1, 2.0, 2.9, 3.4, 3.65]
    candidates = _one(wp)
    road = RoadBoundaries(_line(4.0)[None])
    layer = SafetyLayer(VEHICLE, SafetyConfig(time_budget_s=0.0, road_check="centre", use_mpc=False))
    traj = layer.plan(candidates, EgoState(speed=15.0), None, road)
    assert traj.status == PlanStatus.REFINED_NOMINAL, (traj.reasons, [v.verdict for v in traj.verdicts])
    assert traj.y[traj.t <= 3.0].max() < 4.0


def _lane_quads(y_centre: float, direction: float, width: float = 4.0, x0=-50.0, x1=50.0) -> np.ndarray:
    """Quads of a straight lane along x (direction +1 or -1), side 0 first as the extractor writes them."""
    xs = np.arange(x0, x1 + 1e-9, 1.0)[::int(direction)]
    side0 = np.stack([xs, np.full_like(xs, y_centre - direction * width / 2)], -1)
    side1 = np.stack([xs, np.full_like(xs, y_centre + direction * width / 2)], -1)
    return np.stack([side0[:-1], side0[1:], side1[1:], side1[:-1]], 1)


def test_drivable_edges_cut_a_painted_line_with_traffic_the_same_way_on_both_sides():
    between = _line(0.0, -40, 40, 81)
    outer = _line(4.0, -40, 40, 81)
    for direction, kept in ((+1, False), (-1, True)):
        quads = np.concatenate([_lane_quads(-2.0, +1), _lane_quads(2.0, direction)])
        road_map = RoadMap((between, outer), np.array([MapClass.BOUNDARY, MapClass.BOUNDARY], np.int8), quads,
                           np.zeros((0, 2, 2)))
        cut_between, cut_outer = drivable_edges(road_map)
        # a line between lanes flowing the same way is no edge; between opposing lanes it stays one
        assert np.isfinite(cut_between).all(-1).mean() == (1.0 if kept else 0.0)
        assert np.isfinite(cut_outer).all()  # nothing beyond the outer line


def test_a_divider_is_an_edge_between_opposing_lanes_only():
    # highway-env judges a car on the road while it is on a lane of its own heading: over the centre
    # line of a two-way road it is off the road, across a divider between lanes of one way it is not
    divider = _line(0.0, -40, 40, 81)
    for direction, edge in ((+1, False), (-1, True)):
        quads = np.concatenate([_lane_quads(-2.0, +1), _lane_quads(2.0, direction)])
        road_map = RoadMap((divider,), np.array([MapClass.DIVIDER], np.int8), quads, np.zeros((0, 2, 2)))
        edges = drivable_edges(road_map)
        assert len(edges) == (1 if edge else 0)
        if edge:
            assert np.isfinite(edges[0]).all()


@pytest.mark.parametrize("scene, seed", [("roundabout", 2000100), ("intersection", 2000101)])
def test_the_expert_keeps_its_centre_on_the_simulators_roads(scene, seed):
    pytest.importorskip("highway_env")
    from cogad.sim.raster import BevSpec
    from cogad.sim.simulator import HighwayEnvSimulator

    # the ring's outer line is painted across every entry: before the cut, the expert's own plan
    # crossed it on entering; a junction's turns cross no centre line of the roads they leave or join
    # (the lane rule too: the expert keeps its centre on its lanes)
    sim = HighwayEnvSimulator(scene, seed, 1.0, spec=BevSpec(), expert_drives=True)
    exits = []
    for _ in range(60):
        obs = sim.observe()
        plan = np.vstack([[0.0, 0.0], obs.expert_plan()])
        for rule in ("centre", "lane"):
            road = RoadCheck.of(obs.boundaries, rule, VEHICLE.length, VEHICLE.width)
            exits.append(road.first_exit(from_positions(np.arange(7) * 0.5, plan[None]))[0])
        sim.step(0.0, 0.0)
    sim.close()
    assert np.isinf(exits).all(), exits


def test_the_road_is_checked_on_the_rows_asked_and_only_on_them():
    line = RoadBoundaries(_line(1.5)[None])
    centre = RoadCheck.of(line, "centre", VEHICLE.length, VEHICLE.width)
    across = _path(lambda x: 0.1 * x)  # crosses the line at x = 15 m
    along = _path(lambda x: np.zeros_like(x))
    both = DenseTrajectories(across.t, *(np.concatenate([getattr(across, f), getattr(along, f), getattr(across, f)])
                                         for f in ("xy", "yaw", "speed", "accel", "jerk", "curvature")))
    every = centre.first_exit(both)
    assert np.isfinite(every[0]) and np.isinf(every[1]) and every[2] == every[0]
    some = centre.first_exit(both, np.array([True, True, False]))
    assert some[0] == every[0] and np.isinf(some[1]) and np.isinf(some[2])  # the last one is not looked at
    assert np.isinf(centre.first_exit(both, np.zeros(3, bool))).all()


def test_the_centre_rule_finds_the_first_crossing_step_shapely_finds_on_random_roads():
    # random straight, circular and crossing boundaries and random bending paths, many of them
    # crossing: the compiled grid search finds, for every path, the first step whose centre
    # segment meets a boundary segment, as shapely does testing every step against every segment
    from shapely.geometry import LineString, MultiLineString

    rng = np.random.default_rng(5)
    u = np.linspace(0.0, 1.0, 30)
    crossing = clear = 0
    for _ in range(6):
        lines = []
        for kind in rng.integers(0, 3, 5):
            if kind == 0:
                lines.append(np.stack([-20 + 140 * u, np.full(30, rng.uniform(-12, 12))], -1))
            elif kind == 1:
                r, c = rng.uniform(8, 30), rng.uniform(-10, 60, 2)
                lines.append(np.stack([c[0] + r * np.cos(2 * np.pi * u), c[1] + r * np.sin(2 * np.pi * u)], -1))
            else:
                lines.append(np.stack([np.full(30, rng.uniform(5, 80)), -30 + 60 * u], -1))
        boundaries = RoadBoundaries(np.array(lines))
        t = np.arange(0.0, 3.0 + 1e-9, 0.1)
        speed, lateral = rng.uniform(0, 30, 40), rng.uniform(-10, 10, 40)
        xy = np.stack([speed[:, None] * t, lateral[:, None] * (t / 3) ** 2], -1)
        first = RoadCheck.of(boundaries, "centre", VEHICLE.length, VEHICLE.width).first_exit(from_positions(t, xy))
        road = MultiLineString([tuple(map(tuple, s)) for s in boundary_segments(boundaries)])
        expected = np.full(len(xy), np.inf)
        for i, path in enumerate(xy):
            for k in range(len(t) - 1):
                if LineString([tuple(path[k]), tuple(path[k + 1])]).intersects(road):
                    expected[i] = t[k + 1]
                    break
        np.testing.assert_allclose(first, expected)
        crossing, clear = crossing + np.isfinite(expected).sum(), clear + np.isinf(expected).sum()
    assert crossing >= 50 and clear >= 10


def test_a_boundary_far_away_widens_the_grid_cells_and_misses_no_crossing():
    # one edge across the path and a stray one 5e9 m off: the grid's cells grow so that every key
    # fits, and the crossing is still found where it is
    from cogad.safety.road import MAX_CELLS_PER_AXIS, SegmentCells

    near, far = _line(1.0), np.stack([np.full(60, 5e9), np.linspace(0.0, 10.0, 60)], -1)
    boundaries = RoadBoundaries(np.array([near, far]))
    check = RoadCheck.of(boundaries, "centre", VEHICLE.length, VEHICLE.width)
    assert check.segment_cells.cell > 1.0 and check.segment_cells.columns <= MAX_CELLS_PER_AXIS + 1
    first = check.first_exit(_path(lambda x: 0.05 * x))  # y = 1 at x = 20 m, 2 s at 10 m/s
    assert first[0] == pytest.approx(2.0, abs=0.1 + 1e-9)
    assert np.isinf(check.first_exit(_path(lambda x: 0.0 * x)))[0]
    assert isinstance(check.segment_cells, SegmentCells)


def _lanes(*lines, width: float = 4.0) -> RoadBoundaries:
    return RoadBoundaries(np.zeros((0, 2, 2)), np.zeros(0, bool), tuple(lines), (width,) * len(lines))


def test_the_centre_stays_on_the_lane_it_is_nearest_by_distance_and_heading():
    from cogad.safety.road import LANE_MARGIN_M

    lane = _line(0.0)
    drift = _path(lambda x: 0.1 * x)  # 10 m/s, sideways at 1 m/s: y = t
    alone = RoadCheck.of(_lanes(lane), "lane", VEHICLE.length, VEHICLE.width)
    # no lane beside it: off once the centre is within LANE_MARGIN_M of the lane's edge
    first = alone.first_exit(drift)[0]
    assert first == pytest.approx(np.ceil((2.0 - LANE_MARGIN_M) / 0.1 - 1e-6) * 0.1)
    # a lane change into a lane of the same way alongside is no exit; into one of the other way it is
    same_way = RoadCheck.of(_lanes(lane, _line(4.0)), "lane", VEHICLE.length, VEHICLE.width)
    assert np.isinf(same_way.first_exit(drift)[0])
    other_way = RoadCheck.of(_lanes(lane, _line(4.0)[::-1]), "lane", VEHICLE.length, VEHICLE.width)
    assert other_way.first_exit(drift)[0] == pytest.approx(first)
    # the edges alone (no lanes), and the centre and footprint rules, do not judge by lanes
    assert np.isinf(RoadCheck.of(RoadBoundaries(np.zeros((0, 2, 2))), "lane", 5, 2).first_exit(drift)[0])
    for rule in ("centre", "footprint"):
        assert np.isinf(RoadCheck.of(_lanes(lane), rule, VEHICLE.length, VEHICLE.width).first_exit(drift)[0])
    # a car off every lane already is left to the edges: the map has no lane where it is
    beside = _path(lambda x: 6.0 + 0.1 * x)
    assert np.isinf(alone.first_exit(beside)[0])


def test_a_lane_that_turns_off_is_no_lane_alongside():
    # a roundabout entry meeting its ring: the centre drifts toward the ring lane, which runs 0.8 rad
    # across the entry; the entry stays the lane nearest by distance and heading, and the car is off
    # the road once its centre nears the entry's edge (highway-env took a car off the road so)
    entry = _line(0.0, -20.0, 60.0, 81)
    ring = np.stack([np.linspace(0.0, 60.0, 61), 3.9 + np.tan(0.8) * np.linspace(0.0, 60.0, 61)], -1)
    drift = _path(lambda x: 0.1 * x)
    check = RoadCheck.of(_lanes(entry, ring), "lane", VEHICLE.length, VEHICLE.width)
    assert np.isfinite(check.first_exit(drift)[0])


def test_the_lane_rule_judges_poses_as_highway_env_does():
    """Random poses about highway-env's roundabout (3 m either side of a lane's centre, headings off
    by 0.5 rad): the rule is off the road wherever highway-env's own closest lane and on_lane say so
    (one pose in 1 000 at most: a sine lane's offset measured across its axis) and agrees with it
    on most of the rest (it is stricter within LANE_MARGIN_M of an edge with no lane beside it)."""
    pytest.importorskip("highway_env")
    from cogad.sim.simulator import HighwayEnvSimulator

    sim = HighwayEnvSimulator("roundabout", 2000100)
    network = sim.road.network
    lanes = [lane for tos in network.graph.values() for group in tos.values() for lane in group]
    lines = [np.array([lane.position(s, 0.0) for s in np.linspace(0.0, lane.length, int(np.ceil(lane.length)) + 1)])
             for lane in lanes]
    road = RoadBoundaries(np.zeros((0, 2, 2)), np.zeros(0, bool), tuple(lines),
                          tuple(float(lane.width_at(0.0)) for lane in lanes))
    check = RoadCheck.of(road, "lane", VEHICLE.length, VEHICLE.width)
    rng = np.random.default_rng(3)
    n = 1500
    start, pose = np.zeros((n, 2)), np.zeros((n, 3))
    for i, line in enumerate(rng.choice(np.array(lines, dtype=object), n)):
        k = rng.integers(len(line) - 1)
        heading = float(np.arctan2(*(line[k + 1] - line[k])[::-1]))
        start[i] = line[k]
        pose[i, :2] = line[k] + rng.uniform(-3.0, 3.0) * np.array([-np.sin(heading), np.cos(heading)])
        pose[i, 2] = heading + rng.normal(0.0, 0.5)
    trajectories = DenseTrajectories(np.array([0.0, 0.1]), np.stack([start, pose[:, :2]], 1),
                                     np.stack([pose[:, 2], pose[:, 2]], 1), *(np.zeros((n, 2)),) * 4)
    ours = np.isfinite(check.first_exit(trajectories))
    theirs = np.array([not network.get_lane(network.get_closest_lane_index(p[:2], p[2])).on_lane(p[:2])
                       for p in pose])
    sim.close()
    assert theirs.mean() > 0.15  # the poses put the rule to the test
    assert (~ours & theirs).sum() <= n // 1000, "on the road by the rule, off it in highway-env"
    assert (ours == theirs).mean() >= 0.95


def test_the_simulators_road_carries_its_lanes_with_their_widths():
    pytest.importorskip("highway_env")
    from cogad.sim.simulator import HighwayEnvSimulator

    sim = HighwayEnvSimulator("intersection", 2000101)
    obs = sim.observe()
    sim.close()
    road = obs.boundaries
    assert len(road.lanes) == len(obs.lanes) > 0 and len(road.lane_widths) == len(road.lanes)
    for ours, theirs in zip(road.lanes, obs.lanes):
        np.testing.assert_array_equal(ours, theirs)
    assert set(road.lane_widths) == {4.0}  # highway-env's lane width
    # the ego where the expert left it, on its lane: holding its lane is no exit, leaving it sideways
    # is, by the lanes alone
    lanes_only = RoadBoundaries(np.zeros((0, 2, 2)), np.zeros(0, bool), road.lanes, road.lane_widths)
    check = RoadCheck.of(lanes_only, "lane", VEHICLE.length, VEHICLE.width)
    assert np.isinf(check.first_exit(_path(lambda x: np.zeros_like(x), speed=5.0))[0])
    assert np.isfinite(check.first_exit(_path(lambda x: -0.4 * x, speed=5.0))[0])


def test_a_lane_reaches_past_its_end_as_far_as_highway_env_has_it():
    from cogad.safety.road import LANE_END_REACH_M

    # a lane that ends at x = 20 m, nothing after it: straight on past the end the centre is on the
    # road for LANE_END_REACH_M more (highway-env's roundabout entries end short of their ring)
    check = RoadCheck.of(_lanes(_line(0.0, -20.0, 20.0, 41)), "lane", VEHICLE.length, VEHICLE.width)
    first = check.first_exit(_path(lambda x: np.full_like(x, 0.5)))[0]  # 10 m/s, 0.5 m beside the centre
    assert first == pytest.approx((20.0 + LANE_END_REACH_M) / 10.0, abs=0.1 + 1e-9)
    # and as far only: a lane that ran on would have kept it
    assert np.isinf(RoadCheck.of(_lanes(_line(0.0)), "lane", VEHICLE.length, VEHICLE.width).first_exit(
        _path(lambda x: np.full_like(x, 0.5)))[0])
