"""Feed a controller tick by tick: the safety layer replans at 10 Hz behind a slower car, and a 50 Hz
controller polls each hand-off between the planning ticks. Each tick carries the last hand-off
into the next (Trajectory.moved), as a real loop does, so the layer can follow it again when nothing
new passes; the hand-off also goes out in the map frame, as an Autoware message.

    python examples/feed_a_controller.py
"""
import json

import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import Candidates, EgoState, PredictedAgents, VehicleParams

PLAN_DT, CONTROL_DT = 0.1, 0.02  # planning at 10 Hz, control at 50 Hz


def lane_candidates(speed: float) -> Candidates:
    """Your planner: keep the lane at the current speed, or at 80, 60, 40 % of it (6 waypoints at 0.5 s)."""
    t = np.arange(1, 7) * 0.5
    paths = [np.stack([share * speed * t, 0.0 * t], -1) for share in (1.0, 0.8, 0.6, 0.4)]
    return Candidates(np.stack(paths), np.array([0.7, 0.15, 0.1, 0.05]), np.arange(4), np.zeros(4, int))


def lead_car(gap: float, speed: float) -> PredictedAgents:
    """The car ahead in the ego frame, forecast at constant speed over 3 s."""
    t = np.arange(1, 7) * 0.5
    future = np.stack([gap + speed * t, 0.0 * t, 0.0 * t], -1)[None, None]
    return PredictedAgents(np.array([[gap, 0.0, 0.0, 4.5, 2.0]]), np.ones(1), np.zeros(1, int), future, np.ones((1, 1)))


def main(ticks: int = 40) -> dict:
    layer = SafetyLayer(VehicleParams(), SafetyConfig(time_budget_s=0.0))  # no wall-clock budget: reproducible
    x, y, yaw, speed, accel = 0.0, 0.0, 0.0, 20.0, 0.0  # the ego in the map
    lead_x, lead_speed = 45.0, 12.0  # a slower car ahead in the same lane
    previous, statuses, gaps, speeds = None, [], [], []
    for tick in range(ticks):
        gap = lead_x - x
        traj = layer.plan(lane_candidates(speed), EgoState(speed=speed, accel=accel), lead_car(gap, lead_speed),
                          previous=previous)
        statuses.append(traj.status.value)
        message = traj.in_map_frame(x, y, yaw).to_autoware(frame_id="map", stamp_s=tick * PLAN_DT)
        # the controller polls the hand-off at its own rate until the next plan arrives
        start = (x, y, yaw)
        for k in range(int(round(PLAN_DT / CONTROL_DT))):
            point = traj.sample(k * CONTROL_DT)
            accel = point["accel"]
            yaw += speed * point["curvature"] * CONTROL_DT
            x += speed * np.cos(yaw) * CONTROL_DT
            y += speed * np.sin(yaw) * CONTROL_DT
            speed = max(0.0, speed + accel * CONTROL_DT)
        lead_x += lead_speed * PLAN_DT
        # the last hand-off as the next tick sees it: the ego moved by (dx, dy, dyaw) in its old frame
        c, s = np.cos(start[2]), np.sin(start[2])
        dx, dy = x - start[0], y - start[1]
        previous = traj.moved(c * dx + s * dy, -s * dx + c * dy, yaw - start[2], PLAN_DT)
        gaps.append(lead_x - x)
        speeds.append(speed)
    counts = {status: statuses.count(status) for status in sorted(set(statuses))}
    print(f"{ticks} ticks at 10 Hz, each polled {int(round(PLAN_DT / CONTROL_DT))} times at 50 Hz; statuses {counts}")
    print(f"speed {speeds[0]:.1f} -> {speeds[-1]:.1f} m/s behind a car at {lead_speed:.0f} m/s; "
          f"smallest gap {min(gaps):.1f} m (bumper to bumper {min(gaps) - 4.5:.1f} m)")
    print(f"last message: {len(message['points'])} points in frame {message['header']['frame_id']!r}")
    return {"statuses": statuses, "gaps": gaps, "speeds": speeds, "autoware": message}


if __name__ == "__main__":
    result = main()
    print(json.dumps({"statuses": sorted(set(result["statuses"])), "smallest_gap_m": min(result["gaps"])}))
