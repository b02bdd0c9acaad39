"""BEV figure in the style of the paper's qualitative figure: the top 3 modes of the most likely
intent, the best mode of each of the top 10 intents, the ground truth in green, the refined hand-off,
and the predicted agents with their most likely forecasts."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cogad.sim.raster import BevSpec  # noqa: E402
from cogad.dataset.sample import DrivingSample  # noqa: E402
from cogad.model.network import PlanOutput  # noqa: E402
from cogad.perception.columns import AgentColumn, DetectionBoxColumn  # noqa: E402
from cogad.safety.geometry import box_corners  # noqa: E402
from cogad.safety.handoff import Trajectory  # noqa: E402


def _box(ax, x, y, yaw, length, width, **style):
    pts = box_corners(np.array([x, y]), yaw, length, width)[[0, 1, 2, 3, 0]]  # closed outline
    ax.plot(-pts[:, 1], pts[:, 0], **style)  # plotted with forward up and left to the left


def plot_plan(sample: DrivingSample, spec: BevSpec, out: PlanOutput, handoff: Trajectory | None, path: str | Path,
              title: str = "") -> Path:
    fig, ax = plt.subplots(figsize=(5, 8))
    drivable = sample.raster[0].astype(float)
    boundary = sample.raster[1].astype(float)
    ax.imshow(0.15 * drivable + 0.5 * boundary, cmap="Greys", vmin=0, vmax=1,
              extent=(-spec.y_range[1], -spec.y_range[0], spec.x_range[0], spec.x_range[1]))
    probs = out.intent_probs[0].detach().numpy()
    modes = out.mode_probs[0].detach().numpy()
    traj = out.trajectories[0].detach().numpy()
    order = np.argsort(-probs)
    for i in order[:10]:  # best mode of each of the top 10 intents
        m = int(modes[i].argmax())
        ax.plot(-traj[i, m, :, 1], traj[i, m, :, 0], color="tab:blue", alpha=0.25 + 0.5 * probs[i] / probs.max(), lw=1)
    top = order[0]
    for rank, m in enumerate(np.argsort(-modes[top])[:3]):  # top 3 modes of the most likely intent
        ax.plot(-traj[top, m, :, 1], traj[top, m, :, 0], color="tab:purple", lw=2.5 - 0.6 * rank, marker="o", ms=2,
                label="top intent, top 3 modes" if rank == 0 else None)
    gt = sample.ego_future[sample.ego_future_mask]
    ax.plot(-gt[:, 1], gt[:, 0], color="tab:green", lw=2.5, marker="o", ms=3, label="ground truth")
    if handoff is not None:
        ax.plot(-handoff.y, handoff.x, color="tab:red", lw=1.8, label=f"hand-off ({handoff.status.value})")
    det = out.detections
    scores = det.scores[0].detach().numpy()
    boxes, yaw = det.boxes[0].detach().numpy(), det.yaw[0].detach().numpy()
    fc = out.forecasts[0].detach().numpy()
    fprob = out.forecast_probs[0].detach().numpy()
    for q in np.flatnonzero(scores >= 0.3):
        d = DetectionBoxColumn
        _box(ax, boxes[q, d.X], boxes[q, d.Y], yaw[q], boxes[q, d.LENGTH], boxes[q, d.WIDTH], color="tab:orange", lw=1.2)
        best = fc[q, int(fprob[q].argmax())]
        ax.plot(-best[:, 1], best[:, 0], color="tab:orange", lw=1, ls="--")
    for a in np.flatnonzero(sample.agents_mask):  # ground-truth agents, thin black
        x, y, yw, length, width = sample.agents[a, [AgentColumn.X, AgentColumn.Y, AgentColumn.YAW, AgentColumn.LENGTH, AgentColumn.WIDTH]]
        _box(ax, x, y, yw, length, width, color="black", lw=0.6)
    _box(ax, 0.0, 0.0, 0.0, 5.0, 2.0, color="tab:green", lw=1.5)
    ax.set_xlim(-spec.y_range[1], -spec.y_range[0])
    ax.set_ylim(spec.x_range[0], spec.x_range[1])
    ax.set_xlabel("left  <-  y [m]  ->  right")
    ax.set_ylabel("x [m] (forward)")
    ax.set_title(title or "CogAD plan")
    ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
