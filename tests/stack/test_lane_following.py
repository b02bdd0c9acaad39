"""Forecasts along the map's lanes for the agents read off the sensor's occupancy."""
import numpy as np
import pytest

from cogad.sim.raster import BevRenderer, BevSpec, SensorFrame
from cogad.sim.road_map import MapClass, RoadMap
from cogad.sim.simulator import HighwayEnvSimulator
from cogad.stack.lane_following import LaneGraph, along_path
from cogad.stack.occupancy import LANE_PATHS, OCCUPANCY_CLASS, blob_motions, occupancy_agents

RADIUS = 12.0  # a junction turn's radius [m]
CENTRE = np.array([30.0, RADIUS])  # a left turn that starts at (30, 0) heading +x


def _arc(start: float, end: float) -> np.ndarray:
    a = np.linspace(start, end, 40)
    return CENTRE + RADIUS * np.c_[np.sin(a), -np.cos(a)]


def _junction() -> LaneGraph:
    """An approach lane along +x to (30, 0), and on from it straight, a left turn and a right turn."""
    approach = np.c_[np.linspace(0.0, 30.0, 31), np.zeros(31)]
    straight = np.c_[np.linspace(30.0, 70.0, 41), np.zeros(41)]
    left = _arc(0.0, np.pi / 2)
    right = np.array([30.0, -RADIUS]) + RADIUS * np.c_[np.sin(np.linspace(0, np.pi / 2, 40)),
                                                       np.cos(np.linspace(0, np.pi / 2, 40))]
    left_exit = np.c_[np.full(20, CENTRE[0] + RADIUS), np.linspace(RADIUS, RADIUS + 38.0, 20)]
    return LaneGraph.from_centrelines([approach, straight, left, right, left_exit])


def _raster_of(boxes_by_time: list[np.ndarray]) -> np.ndarray:
    """The raster of a standing ego at the origin that saw these agent boxes (oldest first)."""
    spec = BevSpec()
    renderer = BevRenderer(spec, RoadMap((), np.zeros(0, np.int8), np.zeros((0, 4, 2)), np.zeros((0, 2, 2))))
    frames = [SensorFrame(np.zeros(2), 0.0, boxes[None]) for boxes in boxes_by_time]
    return renderer.render(frames).astype(np.float32)


def _turning_car(speed: float, angle_now: float) -> list[np.ndarray]:
    """A 5 x 2 m car driving the left turn at `speed`, at angle_now into it at t = 0, over the BEV's history."""
    boxes = []
    for h in BevSpec().history_s:  # oldest first
        a = angle_now - speed * h / RADIUS
        xy = CENTRE + RADIUS * np.array([np.sin(a), -np.cos(a)])
        boxes.append(np.array([xy[0], xy[1], a, 5.0, 2.0]))
    return boxes


def test_the_lanes_join_where_one_ends_and_the_next_starts_heading_on():
    graph = _junction()
    assert graph.successors[0] == (1, 2, 3)  # the approach goes on straight, left and right
    assert graph.successors[2] == (4,)  # the left turn runs into its exit
    assert graph.successors[1] == () and graph.successors[4] == ()
    with pytest.raises(ValueError, match="polyline"):
        LaneGraph.from_centrelines([np.zeros((3, 3))])
    with pytest.raises(ValueError, match="finite"):
        LaneGraph.from_centrelines([np.array([[0.0, 0.0], [np.nan, 1.0]])])
    assert LaneGraph.from_centrelines([]).paths(np.zeros(2), 0.0, 30.0) == []


def test_a_car_in_a_turn_is_forecast_along_its_lane_not_across_the_next_one():
    """A car 30 degrees into a 12 m left turn at 8 m/s: the straight forecast leaves the turn by metres
    within 3 s (into the lanes beside it), the lane forecast follows the turn and its exit."""
    speed, angle = 8.0, np.radians(30.0)
    raster = _raster_of(_turning_car(speed, angle))
    spec = BevSpec()
    straight = occupancy_agents(raster, spec, 0.0)
    along = occupancy_agents(raster, spec, 0.0, lanes=_junction())
    assert straight.count == along.count == 1
    assert along.futures.shape[1] == 2 + LANE_PATHS

    def off_the_turn(xy: np.ndarray) -> np.ndarray:
        """Distance [m] from the turn and its exit."""
        on_arc = np.abs(np.linalg.norm(xy - CENTRE, axis=-1) - RADIUS)
        on_exit = np.where(xy[..., 1] > RADIUS, np.abs(xy[..., 0] - CENTRE[0] - RADIUS), np.inf)
        return np.minimum(on_arc, on_exit)

    assert off_the_turn(straight.futures[0, 0, -1, :2]) > 5.0
    kept = along.mode_probs[0] > 0
    assert np.isclose(along.mode_probs[0].sum(), 1.0) and kept[:3].all()
    assert off_the_turn(along.futures[0, kept, :, :2]).max() < 0.6
    # it goes at the measured speed, along the lane (the middle mode's path length at 3 s)
    measured = np.linalg.norm(blob_motions(raster, spec, 0.0)[0]["velocity"])
    travelled = np.linalg.norm(np.diff(np.vstack([along.boxes[0, :2], along.futures[0, 0, :, :2]]), axis=0), axis=1).sum()
    assert travelled == pytest.approx(measured * 3.0, abs=0.5)
    # the heading follows the lane: at 3 s the car is out of the turn, heading +y
    assert along.futures[0, 0, -1, 2] == pytest.approx(np.pi / 2, abs=0.1)


def test_a_car_before_a_junction_is_forecast_along_every_way_on():
    graph = _junction()
    paths = graph.paths(np.array([20.0, 0.3]), 0.02, 30.0)
    assert len(paths) == 3
    ends = np.array([along_path(p, np.array([20.0, 0.3]), np.array([30.0]), np.array([3.0]))[0, :2] for p in paths])
    assert ends[:, 1].max() > 8.0 and ends[:, 1].min() < -8.0 and (np.abs(ends[:, 1]) < 0.1).any()


def test_a_car_that_matches_no_lane_keeps_its_straight_forecast():
    """A car crossing the lanes (heading across them) and one on a lane heading against it match none."""
    spec = BevSpec()
    graph = _junction()
    for yaw in (np.pi / 2, np.pi):
        boxes = [np.array([10.0 + 6.0 * np.cos(yaw) * -h, 0.0 + 6.0 * np.sin(yaw) * -h, yaw, 5.0, 2.0])
                 for h in spec.history_s]
        raster = _raster_of(boxes)
        straight = occupancy_agents(raster, spec, 0.0)
        along = occupancy_agents(raster, spec, 0.0, lanes=graph)
        np.testing.assert_allclose(along.futures[:, :3], straight.futures)
        np.testing.assert_allclose(along.mode_probs[:, :3], straight.mode_probs)
        assert (along.mode_probs[:, 3:] == 0).all()


def test_along_path_fades_the_cars_offset_and_runs_on_past_the_end():
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    out = along_path(path, np.array([0.0, 0.8]), np.array([5.0, 20.0]), np.array([1.0, 3.0]))
    np.testing.assert_allclose(out[0], [5.0, 0.4, 0.0])  # half the offset left at 1 s of 2
    np.testing.assert_allclose(out[1], [20.0, 0.0, 0.0])  # past the end, straight on, offset gone


def test_the_simulator_hands_the_lanes_in_their_direction_of_travel():
    obs = HighwayEnvSimulator("intersection", 2_000_003).observe()
    graph = LaneGraph.from_centrelines(obs.lanes)
    assert graph.count > 10
    on = graph.match(np.zeros(2), 0.0)  # the ego is on its lane, heading along it
    assert on
    assert not graph.match(np.zeros(2), np.pi)  # nothing runs the other way through the ego


def test_the_simulator_hands_each_lanes_right_of_way_with_it():
    """intersection-v0's priorities: the ego's southern approach 1, the horizontal road 3."""
    from cogad.evaluation.closed_loop.planners import map_lanes
    obs = HighwayEnvSimulator("intersection", 2_000_003).observe()
    assert len(obs.lane_priorities) == len(obs.lanes)
    graph = map_lanes(obs)
    found, level = graph.priorities_at(np.array([[0.0, 0.0], [0.0, 500.0]]), np.zeros(2))
    assert found.tolist() == [True, False] and level[0] == 1  # the ego's approach; nothing far off the map
    assert {0, 1, 2, 3} <= set(graph.priorities)
    highway = HighwayEnvSimulator("highway", 2_000_003).observe()
    assert set(highway.lane_priorities) == {0}  # one road: nobody gives way to anybody
    line = np.array([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="2 centreline priorities for 1 centrelines"):
        RoadMap((line,), np.array([MapClass.CENTRELINE], np.int8), np.zeros((0, 4, 2)), np.zeros((0, 2, 2)), (1, 3)).validate()


def test_a_car_at_the_very_end_of_a_lane_with_nothing_beyond_has_no_lane_to_follow():
    """A car on a lane's last point (where the map is cut) matched it with a path of no length, whose
    direction is undefined (it raised in the closed loop); a car on a point mid-lane goes on along it."""
    graph = LaneGraph.from_centrelines([np.c_[np.linspace(0.0, 10.0, 11), np.zeros(11)]])
    assert graph.paths(np.array([10.0, 0.0]), 0.0, 20.0) == []
    (path,) = graph.paths(np.array([4.0, 0.0]), 0.0, 20.0)
    np.testing.assert_allclose(path[:2], [[4.0, 0.0], [5.0, 0.0]])


def test_at_a_junction_a_car_the_sensor_sees_is_screened_by_its_lane_forecast_alone():
    """A car in the junction's left turn, seen by the sensor and detected by the network: where the
    lanes rank their right of way (a junction's map), the detection is dropped and the sensor's lane
    forecast stands for the car; on lanes of one priority, or none, both are screened."""
    from cogad.safety.types import PredictedAgents
    from cogad.stack.planner import screened_agents

    boxes = _turning_car(4.0, np.radians(10.0))
    raster, spec, plain = _raster_of(boxes), BevSpec(), _junction()
    now = boxes[-1][None]
    steps = np.arange(1, 7)[None, None, :, None] * np.array([2.0, 0.0, 0.0])
    detection = PredictedAgents(now, np.ones(1), np.zeros(1, int), now[:, None, None, :3] + steps, np.ones((1, 1)))
    lines = list(plain.lines)
    ranked = LaneGraph.from_centrelines(lines, (1, 1, 0, 1, 0))
    level = LaneGraph.from_centrelines(lines, (2,) * plain.count)
    assert ranked.ranked and not level.ranked and not plain.ranked
    at_junction = screened_agents(detection, raster, spec, 0.0, lanes=ranked, horizon_s=5.0)
    assert at_junction.count == 1 and (at_junction.classes == OCCUPANCY_CLASS).all()
    for graph in (level, plain):
        both = screened_agents(detection, raster, spec, 0.0, lanes=graph, horizon_s=5.0)
        assert both.count == 2 and sorted(both.classes) == [0, OCCUPANCY_CLASS]


def test_the_sensors_agents_follow_their_lanes_to_the_layers_horizon():
    """Forecast to the hand-off's 5 s, a turning car stays on its turn and exit throughout; forecast
    for 3 s and run on straight from there, as the screening runs a forecast on, it leaves them."""
    from cogad.safety.types import PredictedAgents
    from cogad.stack.occupancy import lengthened
    from cogad.stack.planner import screened_agents

    raster = _raster_of(_turning_car(4.0, np.radians(10.0)))  # mid-turn at 3 s
    spec, graph = BevSpec(), _junction()
    full = screened_agents(PredictedAgents.empty(), raster, spec, 0.0, lanes=graph, horizon_s=5.0)
    short = lengthened(screened_agents(PredictedAgents.empty(), raster, spec, 0.0, lanes=graph), 10)
    assert full.count == short.count == 1 and full.futures.shape[2] == short.futures.shape[2] == 10

    def off_the_turn(xy: np.ndarray) -> np.ndarray:
        """Distance [m] from the turn and its exit."""
        on_arc = np.abs(np.linalg.norm(xy - CENTRE, axis=-1) - RADIUS)
        on_exit = np.where(xy[..., 1] > RADIUS, np.abs(xy[..., 0] - CENTRE[0] - RADIUS), np.inf)
        return np.minimum(on_arc, on_exit)

    turning = 0  # the mode at the measured speed along the first lane: the turn
    assert off_the_turn(full.futures[0, turning, :, :2]).max() < 0.6
    assert off_the_turn(short.futures[0, turning, :, :2]).max() > 2.0


def test_a_forecast_is_run_on_as_the_screening_runs_it_on():
    from cogad.safety.screening import agent_tracks
    from cogad.safety.types import PredictedAgents
    from cogad.stack.occupancy import lengthened

    rng = np.random.default_rng(3)
    futures = np.cumsum(rng.normal(1.0, 0.5, (4, 2, 6, 3)), axis=2)
    agents = PredictedAgents(rng.normal(0, 1, (4, 5)) + [0, 0, 0, 5, 2], np.ones(4), np.zeros(4, int), futures,
                             np.full((4, 2), 0.5))
    long = lengthened(agents, 10)
    assert long.futures.shape == (4, 2, 10, 3)
    np.testing.assert_array_equal(long.futures[:, :, :6], futures)
    t = np.arange(0.0, 5.0 + 1e-9, 0.05)
    ours, theirs = agent_tracks(long, t, 0.0, 0.0), agent_tracks(agents, t, 0.0, 0.0)
    np.testing.assert_allclose(ours.xy, theirs.xy, atol=1e-9)
    np.testing.assert_allclose(ours.yaw, theirs.yaw, atol=1e-9)
    assert lengthened(agents, 6) is agents
    assert lengthened(PredictedAgents.empty(), 10).futures.shape == (0, 6, 10, 3)
