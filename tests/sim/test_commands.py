"""The route command: the data engine records the one the closed loop hands a planner, so that a
network never learns a command it will not be given (one read off the recorded future says where the
expert went)."""
from dataclasses import replace

import numpy as np
import pytest

from cogad.dataset.keyframes import episode_samples, keyframe_steps
from cogad.dataset.sample import SampleLayout
from cogad.sim.commands import Command
from cogad.sim.raster import BevSpec
from cogad.sim.recorder import record_episode
from cogad.sim.scenes import SIM_DT_S
from cogad.sim.simulator import HighwayEnvSimulator
from tests.dataset.synthetic import constant_velocity_log


@pytest.mark.parametrize("scene, seed", [("highway", 2000040), ("intersection", 2000042)])
def test_recorded_commands_and_route_points_are_the_closed_loops(scene, seed):
    log = record_episode(scene, seed)
    steps = keyframe_steps(log, SampleLayout(), BevSpec())
    samples = {s: sample for s, sample in zip(steps, episode_samples(log, BevSpec(), SampleLayout()))}
    sim = HighwayEnvSimulator(scene, seed, expert_drives=True)  # the expert drives on, as when recorded
    seen, points = {}, {}
    while not sim.done and sim.step_index <= steps[-1]:
        if sim.step_index in steps:
            seen[sim.step_index] = int(sim.command())
            points[sim.step_index] = sim.observe().route_points
        sim.step(0.0, 0.0)
    sim.close()
    assert len(seen) >= min(4, len(steps))
    assert {step: int(log.commands[step]) for step in seen} == seen
    for step, handed in points.items():
        np.testing.assert_allclose(samples[step].route_points, handed, atol=1e-3, err_msg=f"step {step}")
    if scene == "intersection":  # the route turns right at the junction: some points lie far to the right
        assert min(float(p[-1, 1]) for p in points.values()) < -20.0


def test_a_lane_change_on_a_straight_road_is_commanded_straight():
    """The expert's lane changes on the highway move it 3-4 m sideways within 3 s; the route goes
    straight on, and so does the command (the future-read rule called them left or right)."""
    log = record_episode("highway", 2000040)
    samples = episode_samples(log, BevSpec(), SampleLayout())
    changes = [s for s in samples if abs(float(s.ego_future[-1, 1])) >= 3.0]
    assert changes
    assert all(int(s.command) == Command.STRAIGHT for s in changes)


def test_an_intersection_turn_is_commanded_before_the_car_turns():
    log = record_episode("intersection", 2000042)  # a right turn
    assert (log.commands == Command.RIGHT).any(), "the route turns right at the junction: the command says so"
    first_turn = int(np.flatnonzero(log.commands == Command.RIGHT)[0])
    heading = log.states[:, 0, 2]
    turned = np.flatnonzero(np.abs(np.angle(np.exp(1j * (heading - heading[0])))) > 0.3)
    assert len(turned) and first_turn < turned[0], (first_turn * SIM_DT_S, turned[0] * SIM_DT_S)


def test_a_log_without_commands_is_refused_by_name():
    log = constant_velocity_log()
    with pytest.raises(ValueError, match="no route commands or route points"):
        episode_samples(replace(log, commands=None), BevSpec(), SampleLayout())


def test_a_car_slowed_before_its_turn_is_still_commanded_to_turn():
    """A car that has slowed to a crawl 5 m before the junction, its route turning left: 3 s ahead is
    still the straight lane, and "straight" there made the network plan to stand still; the route is
    looked at least COMMAND_MIN_LOOKAHEAD_M ahead. Far from the junction the same crawl is straight."""
    sim = HighwayEnvSimulator("intersection", 5)  # a left turn
    assert sim.centreline(60.0, 1.0)[-1, 1] > 5.0
    lane = sim.ego.road.network.get_lane(sim.ego.lane_index)
    sim.ego.speed = 0.5
    sim.ego.position = lane.position(lane.length - 5.0, 0.0)
    assert sim.command() == Command.LEFT
    sim.ego.position = lane.position(lane.length - 40.0, 0.0)
    assert sim.command() == Command.STRAIGHT
    sim.close()
