"""Raw against refined: the network's plan beside the safety layer's hand-off on a few test-seed
scenes, drawn into one PNG (speed over time and the paths from above). The layer scores all of the
network's intent x mode candidates, so its hand-off may refine another candidate than the one the
network's own inference mode picks.

    python examples/compare_raw_and_refined.py [--out raw_vs_refined.png]
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cogad import shipped_checkpoint  # noqa: E402
from cogad.sim.simulator import HighwayEnvSimulator  # noqa: E402
from cogad.stack.inputs import PLAN_DT_S  # noqa: E402
from cogad.stack.planner import NetworkPlanner  # noqa: E402

SCENES = (("highway", 2_000_000), ("merge", 2_000_001), ("roundabout", 2_000_002))


def main(out: str = "raw_vs_refined.png") -> str:
    planner = NetworkPlanner.from_checkpoint(shipped_checkpoint())
    fig, (paths, speeds) = plt.subplots(1, 2, figsize=(12, 4.5))
    for colour, (scene, seed) in zip(("tab:blue", "tab:orange", "tab:green"), SCENES):
        sim = HighwayEnvSimulator(scene, seed, spec=planner.bev_spec)
        obs = sim.observe()
        sim.close()
        planner.reset()
        plan = planner.plan(obs.raster, obs.command, obs.ego, boundaries=obs.boundaries, lane=obs.centreline,
                           route_points=obs.route_points)
        raw, handoff = np.vstack([[0.0, 0.0], plan.raw]), plan.handoff
        raw_t = np.arange(len(raw)) * PLAN_DT_S
        label = f"{scene} {seed} ({handoff.status.value})"
        # forward is up and left is left, as seen from above
        paths.plot(-raw[:, 1], raw[:, 0], "o--", color=colour, ms=3, label=f"{label}: raw")
        paths.plot(-handoff.y, handoff.x, "-", color=colour, label=f"{label}: refined")
        speeds.plot(raw_t[1:], np.linalg.norm(np.diff(raw, axis=0), axis=1) / PLAN_DT_S, "o--", color=colour, ms=3)
        speeds.plot(handoff.t, handoff.speed, "-", color=colour)
        print(f"{label}: raw ends at {np.round(plan.raw[-1], 1).tolist()} m, refined at "
              f"({handoff.x[np.searchsorted(handoff.t, 3.0)]:.1f}, {handoff.y[np.searchsorted(handoff.t, 3.0)]:.1f}) m at 3 s")
    paths.set(xlabel="left <- y [m] -> right", ylabel="x forward [m]", title="paths (dashed: raw, solid: refined)")
    paths.set_xlim(-15, 15)  # sideways stretched against forward: lane changes stay visible
    paths.legend(fontsize=7)
    speeds.set(xlabel="t [s]", ylabel="speed [m/s]", title="speed (raw: mean over each 0.5 s)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="raw_vs_refined.png")
    main(parser.parse_args().out)
