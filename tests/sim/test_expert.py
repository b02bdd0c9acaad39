"""The expert steers as a driver would: through a roundabout (its entry's lane switch, the ring and an
exit) and a highway episode with lane changes, its yaw rate stays within ExpertVehicle's bounds and
changes by at most its yaw acceleration a step, and it stays on the road; highway-env's own lane
controller, in the same roundabout, swerves past those bounds."""
import numpy as np
import pytest

from cogad.sim.recorder import record_episode
from cogad.sim.scenes import SIM_DT_S, ExpertVehicle


def _yaw_rates(log) -> np.ndarray:
    yaw = log.states[:, 0, 2]
    return np.angle(np.exp(1j * np.diff(yaw))) / SIM_DT_S


@pytest.mark.parametrize("scene, seed", [("roundabout", 2000000), ("highway", 2000000)])
def test_the_expert_keeps_its_yaw_rate_and_yaw_acceleration_bounds_and_the_road(scene, seed):
    log = record_episode(scene, seed)
    assert log.outcome == "ok"
    rates = _yaw_rates(log)
    assert np.abs(rates).max() <= ExpertVehicle.MAX_YAW_RATE + 0.02
    # the bound is on the commanded rate at the speed it is commanded at; the speed moves a little
    # within the step
    assert np.abs(np.diff(rates)).max() <= ExpertVehicle.MAX_YAW_ACCEL * SIM_DT_S + 0.05
    assert np.abs(rates).max() > 0.2  # it did turn: the episode exercises the controller


def test_highway_envs_own_controller_swerves_past_the_bounds_in_the_same_roundabout(monkeypatch):
    from highway_env.vehicle.behavior import IDMVehicle

    monkeypatch.setattr(ExpertVehicle, "steering_control", IDMVehicle.steering_control)
    rates = _yaw_rates(record_episode("roundabout", 2000000))
    assert np.abs(rates).max() > ExpertVehicle.MAX_YAW_RATE + 0.3
    assert np.abs(np.diff(rates)).max() > 2 * ExpertVehicle.MAX_YAW_ACCEL * SIM_DT_S
