"""Put the safety layer behind a planner of your own: three candidate paths, a car parked in the
lane, and what the layer hands a controller (status, reasons, one verdict per candidate, the
Autoware message).

    python examples/safety_filter_any_planner.py
"""
import json

import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import Candidates, EgoState, PredictedAgents, RoadBoundaries, VehicleParams


def main() -> dict:
    layer = SafetyLayer(VehicleParams(), SafetyConfig(time_budget_s=0.0))  # no wall-clock budget: reproducible
    t = np.arange(1, 7) * 0.5  # your planner's waypoints: 6 at 0.5 s
    keep_lane = np.stack([18.0 * t, 0.0 * t], -1)
    change_left = np.stack([18.0 * t, 3.5 * 0.5 * (1 - np.cos(np.pi * np.minimum(t / 2.5, 1.0)))], -1)  # in 2.5 s
    slow_down = np.stack([18.0 * t - 1.5 * t ** 2, 0.0 * t], -1)
    candidates = Candidates(np.stack([keep_lane, change_left, slow_down]), probabilities=np.array([0.6, 0.3, 0.1]),
                            intent_ids=np.arange(3), mode_ids=np.zeros(3, int))
    # a parked car 45 m ahead in the ego lane: x, y, yaw, length, width now, and its forecast (1 mode)
    parked = PredictedAgents(np.array([[45.0, 0.0, 0.0, 4.5, 2.0]]), confidence=np.ones(1), classes=np.zeros(1, int),
                             futures=np.tile([45.0, 0.0, 0.0], (1, 1, 6, 1)), mode_probs=np.ones((1, 1)))
    # the road edges: 2 m right of the ego lane and 5.5 m left of it (a two-lane road)
    x = np.linspace(-20.0, 150.0, 80)
    road = RoadBoundaries(np.stack([np.stack([x, np.full_like(x, -2.0)], -1), np.stack([x, np.full_like(x, 5.5)], -1)]))
    traj = layer.plan(candidates, EgoState(speed=18.0), parked, road)
    print(f"status {traj.status.value}, reasons {list(traj.reasons)}")
    for verdict in traj.verdicts:
        print(f"  candidate {verdict.index}: {verdict.verdict}")
    message = traj.to_autoware(frame_id="base_link", stamp_s=0.0)
    print(f"hand-off: {len(message['points'])} points over {traj.t[-1]:.1f} s, ends at x={traj.x[-1]:.1f} m y={traj.y[-1]:.1f} m")
    return {"status": traj.status.value, "verdicts": [v.verdict for v in traj.verdicts], "autoware": message}


if __name__ == "__main__":
    result = main()
    print(json.dumps({k: v for k, v in result.items() if k != "autoware"}))
