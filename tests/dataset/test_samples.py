import numpy as np
import pytest

from cogad.safety.geometry import box_corners
from cogad.dataset.keyframes import episode_samples, keyframe_steps
from cogad.sim.raster import BevRenderer, BevSpec, SensorFrame
from cogad.sim.road_map import MapClass, RoadMap
from cogad.dataset.sample import SampleLayout
from cogad.sim.commands import Command, driving_command
from tests.dataset.synthetic import constant_velocity_log

EMPTY_MAP = RoadMap((), np.zeros(0, np.int8), np.zeros((0, 4, 2)), np.zeros((0, 2, 2)))


@pytest.mark.parametrize("lateral, expected", [(2.0, Command.LEFT), (1.99, Command.STRAIGHT), (-1.99, Command.STRAIGHT),
                                               (-2.0, Command.RIGHT), (0.0, Command.STRAIGHT), (7.0, Command.LEFT)])
def test_command_rule_uses_last_waypoint(lateral, expected):
    future = np.zeros((6, 2))
    future[:, 0] = np.arange(1, 7) * 5.0
    future[-1, 1] = lateral
    assert driving_command(future, np.ones(6, bool)) == expected


def test_command_rule_uses_last_valid_waypoint():
    future = np.zeros((6, 2))
    future[2, 1] = 3.0
    future[5, 1] = -3.0
    mask = np.array([1, 1, 1, 0, 0, 0], bool)
    assert driving_command(future, mask) == Command.LEFT
    assert driving_command(future, np.zeros(6, bool)) == Command.STRAIGHT


def test_constant_speed_straight_gives_x_equals_v_t():
    log = constant_velocity_log(speed=10.0, agent_speed=12.0, agent_offset=(15.0, -4.0))
    samples = episode_samples(log, BevSpec(), SampleLayout())
    assert len(samples) == len(keyframe_steps(log, SampleLayout(), BevSpec())) > 5
    t = 0.5 * np.arange(1, 7)
    for s in samples:
        np.testing.assert_allclose(s.ego_future[:, 0], 10.0 * t, atol=1e-4)
        np.testing.assert_allclose(s.ego_future[:, 1:], 0.0, atol=1e-5)
        assert s.command == Command.STRAIGHT
        np.testing.assert_allclose(s.ego_state, [10.0, 0.0, 0.0], atol=1e-4)
        # the agent starts 15 m ahead, 4 m to the right, and gains 2 m/s on the ego
        gap = 15.0 + 2.0 * float(s.time_s)
        if gap <= 30.0:
            assert s.agents_mask.sum() == 1
            np.testing.assert_allclose(s.agents[0, :2], [gap, -4.0], atol=1e-4)
            assert s.agents[0, 5] == pytest.approx(12.0)
            # futures stay in the keyframe's ego frame: the agent advances at its own 12 m/s
            np.testing.assert_allclose(s.agent_future[0, :, 0], gap + 12.0 * t, atol=1e-4)
        else:
            assert s.agents_mask.sum() == 0


def test_map_elements_are_fixed_length_and_inside_range():
    log = constant_velocity_log()
    spec, layout = BevSpec(), SampleLayout(points_per_element=20)
    sample = episode_samples(log, spec, layout)[0]
    pts = sample.map_points[sample.map_mask]
    assert len(pts) == 5  # 2 centrelines, 2 boundaries, 1 divider
    assert set(sample.map_classes[sample.map_mask]) == {MapClass.CENTRELINE, MapClass.BOUNDARY, MapClass.DIVIDER}
    assert np.all((spec.x_range[0] <= pts[..., 0]) & (pts[..., 0] <= spec.x_range[1]))
    assert np.all((spec.y_range[0] <= pts[..., 1]) & (pts[..., 1] <= spec.y_range[1]))
    spacing = np.linalg.norm(np.diff(pts, axis=1), axis=-1)
    np.testing.assert_allclose(spacing, np.broadcast_to(spacing[:, :1], spacing.shape), rtol=1e-3)  # equal arc-length spacing


def _pixel_mask(spec: BevSpec, boxes_ego: np.ndarray, shrink: float) -> np.ndarray:
    """Pixels whose centre lies inside every box shrunk (shrink > 0) or grown (< 0) by |shrink| [m]."""
    centres = spec.pixel_centres()
    inside = np.zeros(centres.shape[:2], bool)
    for x, y, yaw, length, width in boxes_ego:
        d = centres - [x, y]
        lon = d[..., 0] * np.cos(yaw) + d[..., 1] * np.sin(yaw)
        lat = -d[..., 0] * np.sin(yaw) + d[..., 1] * np.cos(yaw)
        inside |= (np.abs(lon) <= length / 2 - shrink) & (np.abs(lat) <= width / 2 - shrink)
    return inside


def test_raster_shows_agents_where_their_boxes_are():
    spec = BevSpec()
    renderer = BevRenderer(spec, EMPTY_MAP)
    rng = np.random.default_rng(3)
    ego_xy, ego_yaw = np.array([100.0, -20.0]), 0.7
    for _ in range(20):
        local = np.column_stack([rng.uniform(-28, 28, 4), rng.uniform(-13, 13, 4), rng.uniform(-np.pi, np.pi, 4),
                                 rng.uniform(3, 8, 4), rng.uniform(1.5, 3, 4)])
        c, s = np.cos(ego_yaw), np.sin(ego_yaw)
        world = local.copy()
        world[:, 0] = ego_xy[0] + c * local[:, 0] - s * local[:, 1]
        world[:, 1] = ego_xy[1] + s * local[:, 0] + c * local[:, 1]
        world[:, 2] = local[:, 2] + ego_yaw
        frame = SensorFrame(ego_xy, ego_yaw, world)
        raster = renderer.render([frame] * len(spec.history_s))
        agents = raster[spec.channel_names.index("agents_t-0.0")]
        pixel = float(np.hypot(*spec.resolution))
        assert agents[_pixel_mask(spec, local, shrink=pixel)].all(), "a pixel well inside a box is empty"
        assert not agents[~_pixel_mask(spec, local, shrink=-pixel)].any(), "a pixel well outside every box is set"


def test_raster_history_reveals_ego_speed():
    """Dashes drawn in each frame's own ego frame slide back by v*dt: the speed can be read off the raster."""
    spec = BevSpec(history_s=(0.3, 0.2, 0.1, 0.0))
    for speed in (5.0, 15.0, 28.0):
        log = constant_velocity_log(speed=speed, agent_offset=(500.0, 0.0))
        sample = episode_samples(log, spec, SampleLayout())[0]
        oldest = sample.raster[spec.channel_names.index("dashes_t-0.3")].astype(float)
        newest = sample.raster[spec.channel_names.index("dashes_t-0.0")].astype(float)
        pixel_x = spec.resolution[0]
        shifts = np.arange(0, 30)
        # rows grow backwards (x decreases), so dashes move to larger row indices as the ego advances
        scores = [np.sum(newest[k:] * oldest[: oldest.shape[0] - k]) for k in shifts]
        estimated = shifts[int(np.argmax(scores))] * pixel_x / 0.3
        assert estimated == pytest.approx(speed, abs=pixel_x / 0.3 + 1e-6)


def test_static_layers_follow_the_road():
    spec = BevSpec()
    log = constant_velocity_log()
    sample = episode_samples(log, spec, SampleLayout())[0]
    drivable = sample.raster[0]
    lateral = spec.pixel_centres()[0, :, 1]
    # two 4 m lanes from y=+2 to y=-6 are drivable, the rest of each row is not
    row = drivable[50]
    assert row[(lateral < 1.7) & (lateral > -5.7)].all()
    assert not row[(lateral > 2.4) | (lateral < -6.4)].any()


def test_box_corners_used_by_renderer_match_box_size():
    c = box_corners(np.array([1.0, 2.0]), 0.3, 5.0, 2.0)
    edges = np.linalg.norm(np.diff(np.vstack([c, c[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(sorted(edges), [2.0, 2.0, 5.0, 5.0])
