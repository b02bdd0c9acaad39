import numpy as np
import pytest

from cogad.safety.geometry import box_corners, wrap_angle
from cogad.sim.frames import ego_to_world, from_highway_env, world_to_ego


def test_world_ego_round_trip():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 2)) * 30
    pose, yaw = np.array([3.0, -7.0]), 1.1
    np.testing.assert_allclose(ego_to_world(world_to_ego(pts, pose, yaw), pose, yaw), pts, atol=1e-9)


def test_point_ahead_and_left_of_ego():
    # ego facing +y (north): a point further north is ahead, a point to the west is on its left
    local = world_to_ego(np.array([[0.0, 10.0], [-5.0, 0.0]]), np.zeros(2), np.pi / 2)
    np.testing.assert_allclose(local, [[10.0, 0.0], [0.0, 5.0]], atol=1e-9)


def test_highway_env_mirror():
    xy, yaw = from_highway_env(np.array([1.0, 4.0]), 0.3)
    np.testing.assert_allclose(xy, [1.0, -4.0])
    assert yaw == pytest.approx(-0.3)


def test_wrap_angle_range():
    angles = np.linspace(-20, 20, 1001)
    wrapped = wrap_angle(angles)
    assert np.all(wrapped >= -np.pi) and np.all(wrapped < np.pi)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-9)


def test_box_corners_ccw():
    c = box_corners(np.zeros(2), 0.0, 4.0, 2.0)
    np.testing.assert_allclose(c, [[2, 1], [-2, 1], [-2, -1], [2, -1]])
    area2 = np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1])
    assert area2 > 0  # counter-clockwise


def test_simulator_left_lane_change_is_left_in_ego_frame():
    """highway-env's lane 0 is the leftmost: a change from lane 2 to lane 1 must come out as y > 0, yaw > 0."""
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle

    road = Road(network=RoadNetwork.straight_road_network(3, length=1000), np_random=np.random.default_rng(0))
    lane = road.network.get_lane(("0", "1", 2))
    vehicle = IDMVehicle(road, lane.position(50, 0), heading=lane.heading_at(50), speed=20.0, target_lane_index=("0", "1", 1),
                         enable_lane_change=False)
    road.vehicles.append(vehicle)
    xy0, yaw0 = from_highway_env(vehicle.position, vehicle.heading)
    track = []
    for _ in range(30):
        road.act()
        road.step(0.1)
        xy, yaw = from_highway_env(vehicle.position, vehicle.heading)
        track.append((*world_to_ego(xy, xy0, yaw0), wrap_angle(yaw - yaw0)))
    track = np.array(track)
    assert track[-1, 1] == pytest.approx(4.0, abs=0.5)  # one lane (4 m) to the left
    assert track[:10, 2].max() > 0.02  # the car first turns left: positive yaw
    assert track[-1, 0] > 50.0  # and kept going forward


def test_simulator_left_turn_is_left_in_ego_frame():
    """intersection-v0 builds ir0 -> il1 as its left turn: the ego must end up heading +90 deg, on the +y side."""
    import gymnasium as gym
    import highway_env  # noqa: F401

    from cogad.sim.scenes import _intersection_expert

    env = gym.make("intersection-v0", config={"destination": "o1", "initial_vehicle_count": 0, "spawn_probability": 0.0}).unwrapped
    env.reset(seed=0)
    env.road.vehicles = [env.vehicle]
    expert = _intersection_expert(env)
    xy0, yaw0 = from_highway_env(expert.position, expert.heading)
    for _ in range(120):
        env.road.act()
        env.road.step(0.1)
    xy, yaw = from_highway_env(expert.position, expert.heading)
    local = world_to_ego(xy, xy0, yaw0)
    assert expert.lane_index[:2] == ("il1", "o1")
    assert wrap_angle(yaw - yaw0) == pytest.approx(np.pi / 2, abs=0.15)
    assert local[1] > 10.0
