"""A car whose reference point slips off its heading is planned for along its course."""
import numpy as np
import pytest

from cogad.safety.config import SafetyConfig
from cogad.safety.handoff import PlanStatus
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import Candidates, EgoState, RoadBoundaries, VehicleParams

CURVATURE, SPEED, ARM = 0.1, 6.0, 2.5  # a 10 m bend at 6 m/s, highway-env's centre 2.5 m ahead of its axle


def _bend_as_driven() -> tuple[np.ndarray, float]:
    """The 0.5 s waypoints of the bend the car's centre drives, and the slip angle it leaves at: on
    the bend, the centre moves at beta off the heading (sin beta = curvature x arm)."""
    beta = float(np.arcsin(CURVATURE * ARM))
    s = SPEED * np.arange(1, 7) * 0.5
    local = np.c_[np.sin(CURVATURE * s), 1.0 - np.cos(CURVATURE * s)] / CURVATURE
    c, sn = np.cos(beta), np.sin(beta)
    return local @ np.array([[c, sn], [-sn, c]]), beta


def _plan(arm: float, agents=None, boundaries=None):
    waypoints, beta = _bend_as_driven()
    candidates = Candidates(waypoints[None], np.ones(1), np.zeros(1, int), np.zeros(1, int), 0.5)
    ego = EgoState(SPEED, 0.0, CURVATURE, float(np.arctan(2.0 * np.tan(beta))))
    return SafetyLayer(VehicleParams(slip_arm_m=arm), SafetyConfig(time_budget_s=0.0)).plan(candidates, ego, agents,
                                                                                       boundaries), waypoints


def _off_course(plan, waypoints) -> np.ndarray:
    at = [int(np.argmin(np.abs(plan.t - t))) for t in (0.5, 1.0, 2.0, 3.0)]
    return np.hypot(plan.x[at] - waypoints[[0, 1, 3, 5], 0], plan.y[at] - waypoints[[0, 1, 3, 5], 1])


def test_a_slipping_car_is_handed_off_its_own_course():
    """Planned as if its centre moved along the heading, the hand-off of the bend the car drives
    started along the heading, 14.5 degrees outside the car's course, and ran 0.7-1.1 m outside it;
    planned from the course, it keeps to the bend within 0.15 m."""
    along_heading, waypoints = _plan(0.0)
    along_course, _ = _plan(ARM)
    assert along_heading.status == along_course.status == PlanStatus.REFINED_NOMINAL
    assert _off_course(along_heading, waypoints).max() > 0.6
    assert _off_course(along_course, waypoints).max() < 0.2
    start = np.arctan2(along_course.y[2] - along_course.y[0], along_course.x[2] - along_course.x[0])
    assert start == pytest.approx(np.arcsin(CURVATURE * ARM), abs=0.02)
    assert along_course.yaw[0] == pytest.approx(start, abs=0.02)  # the hand-off's heading is its course


def test_inputs_that_cannot_be_turned_are_planned_unturned_never_raised():
    """Road edges of the wrong shape cannot be turned into the course's frame: the tick is planned
    as for a car that does not slip (the same hand-off), never with an exception into the loop."""
    edges = RoadBoundaries(np.zeros((2, 5, 3)))
    slipping, _ = _plan(ARM, boundaries=edges)
    still, _ = _plan(0.0, boundaries=edges)
    assert slipping.status == still.status and slipping.reasons == still.reasons
    np.testing.assert_allclose(np.c_[slipping.x, slipping.y], np.c_[still.x, still.y], atol=1e-9)


def test_the_slip_arm_is_validated():
    VehicleParams(slip_arm_m=0.0).validate()
    with pytest.raises(ValueError, match="slip_arm_m"):
        VehicleParams(slip_arm_m=-1.0).validate()
    with pytest.raises(ValueError, match="slip_arm_m"):
        VehicleParams(slip_arm_m=float("nan")).validate()
    assert VehicleParams(slip_arm_m=ARM).course_angle(float("nan")) == 0.0
    assert VehicleParams().course_angle(0.1) == 0.0


def test_after_an_internal_error_a_slipping_car_stops_along_the_lane_as_given(monkeypatch):
    """The stop after an error is planned from the inputs as they came, in the car's own frame: the
    same stop as a car that does not slip, not one along the lane turned into the course's frame."""
    waypoints, _ = _bend_as_driven()
    candidates = Candidates(waypoints[None], np.ones(1), np.zeros(1, int), np.zeros(1, int), 0.5)
    lane = np.c_[np.linspace(0.0, 60.0, 31), np.zeros(31)]

    def broken(*args, **kwargs):
        raise RuntimeError("a bug")

    stops = []
    for arm in (ARM, 0.0):
        layer = SafetyLayer(VehicleParams(slip_arm_m=arm), SafetyConfig(time_budget_s=0.0))
        monkeypatch.setattr(layer, "_plan", broken)
        stops.append(layer.plan(candidates, EgoState(SPEED, 0.0, CURVATURE, 0.5), lane=lane))
    slipping, still = stops
    assert slipping.status == PlanStatus.FALLBACK and any(r.startswith("internal_error") for r in slipping.reasons)
    np.testing.assert_allclose(np.c_[slipping.x, slipping.y], np.c_[still.x, still.y], atol=1e-9)
