"""The shipped CogAD network on a highway-env scene, through the safety layer: what the network
proposes (intent, mode, raw plan) and what the layer hands the controller.

    python examples/network_through_the_safety_layer.py [--scene merge] [--seed 2000000]
"""
import argparse

import numpy as np

from cogad import shipped_checkpoint
from cogad.sim.simulator import HighwayEnvSimulator
from cogad.stack.planner import NetworkPlanner


def main(scene: str = "merge", seed: int = 2_000_000) -> dict:
    planner = NetworkPlanner.from_checkpoint(shipped_checkpoint())  # the stack's default network and safety layer
    sim = HighwayEnvSimulator(scene, seed, spec=planner.bev_spec)  # renders the raster this network reads
    obs = sim.observe()
    plan = planner.plan(obs.raster, obs.command, obs.ego, boundaries=obs.boundaries, lane=obs.centreline,
                           route_points=obs.route_points)
    sim.close()
    handoff = plan.handoff
    print(f"{scene} seed {seed} at t={obs.time_s:.1f} s, {obs.ego.speed:.1f} m/s")
    print(f"network: intent {plan.intent}, mode {plan.mode}, raw plan end {np.round(plan.raw[-1], 1).tolist()} m "
          f"({1e3 * plan.network_s:.0f} ms)")
    print(f"safety layer: {handoff.status.value} {list(handoff.reasons)}, hand-off end "
          f"({handoff.x[-1]:.1f}, {handoff.y[-1]:.1f}) m at {handoff.t[-1]:.1f} s")
    return {"raw": plan.raw, "status": handoff.status.value, "handoff_t": handoff.t}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="merge")
    parser.add_argument("--seed", type=int, default=2_000_000)
    args = parser.parse_args()
    main(args.scene, args.seed)
