"""BEV figure in the style of the paper's qualitative figure: the top 3 modes of the most likely
intent, the best mode of each of the next 9 intents, the ego's recorded future, the refined
hand-off, the predicted agents with their most likely forecasts and the recorded agents, each in its
kind's colour (cogad.figures.colours)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cogad.figures.colours import KIND_COLOURS, KIND_LABELS  # noqa: E402
from cogad.sim.commands import COMMAND_NAMES  # noqa: E402
from cogad.sim.raster import BevSpec  # noqa: E402
from cogad.sim.scenes import scene_name  # noqa: E402
from cogad.sim.simulator import HIGHWAY_ENV_VEHICLE  # noqa: E402
from cogad.dataset.sample import DrivingSample  # noqa: E402
from cogad.model.network import PlanOutput  # noqa: E402
from cogad.perception.columns import AgentColumn, DetectionBoxColumn  # noqa: E402
from cogad.safety.geometry import box_corners  # noqa: E402
from cogad.safety.handoff import Trajectory  # noqa: E402

DETECTION_SCORE = 0.3  # the predicted agents drawn


def _box(ax, x, y, yaw, length, width, **style):
    pts = box_corners(np.array([x, y]), yaw, length, width)[[0, 1, 2, 3, 0]]  # closed outline
    ax.plot(pts[:, 1], pts[:, 0], **style)


def plot_plan(sample: DrivingSample, spec: BevSpec, out: PlanOutput, handoff: Trajectory | None, path: str | Path,
              title: str = "") -> Path:
    """The figure, drawn in the ego frame with forward up and left on the left: the horizontal axis is
    y (positive to the left, so its values fall from left to right), the vertical axis x."""
    c = KIND_COLOURS
    fig, ax = plt.subplots(figsize=(5.4, 9))
    names = spec.channel_names
    drivable = sample.raster[names.index("drivable")].astype(float)
    boundary = sample.raster[names.index("boundary")].astype(float)
    # raster row 0 is the far end (x max), column 0 the left edge (y max)
    ax.imshow(0.15 * drivable + 0.5 * boundary, cmap="Greys", vmin=0, vmax=1, interpolation="nearest",
              extent=(spec.y_range[1], spec.y_range[0], spec.x_range[0], spec.x_range[1]))
    probs = out.intent_probs[0].detach().numpy()
    modes = out.mode_probs[0].detach().numpy()
    traj = out.trajectories[0].detach().numpy()
    order = np.argsort(-probs)
    for i in order[1:10]:  # the best mode of each of the next 9 intents
        m = int(modes[i].argmax())
        ax.plot(traj[i, m, :, 1], traj[i, m, :, 0], color=c["other_intents"], lw=1,
                alpha=0.4 + 0.6 * probs[i] / probs.max())
    top = order[0]
    for rank, m in enumerate(np.argsort(-modes[top])[:3]):  # top 3 modes of the most likely intent
        ax.plot(traj[top, m, :, 1], traj[top, m, :, 0], color=c["network_plan"], lw=2.5 - 0.6 * rank, marker="o",
                ms=2)
    gt = sample.ego_future[sample.ego_future_mask]
    ax.plot(np.r_[0, gt[:, 1]], np.r_[0, gt[:, 0]], color=c["ego"], lw=2.5, marker="o", ms=3)
    if handoff is not None:
        ax.plot(handoff.y, handoff.x, color=c["handoff"], lw=1.8)
    det = out.detections
    scores = det.scores[0].detach().numpy()
    boxes, yaw = det.boxes[0].detach().numpy(), det.yaw[0].detach().numpy()
    fc = out.forecasts[0].detach().numpy()
    fprob = out.forecast_probs[0].detach().numpy()
    for q in np.flatnonzero(scores >= DETECTION_SCORE):
        d = DetectionBoxColumn
        _box(ax, boxes[q, d.X], boxes[q, d.Y], yaw[q], boxes[q, d.LENGTH], boxes[q, d.WIDTH], color=c["agent_predicted"],
             lw=1.2)
        best = fc[q, int(fprob[q].argmax())]
        ax.plot(best[:, 1], best[:, 0], color=c["agent_predicted"], lw=1, ls="--")
    for a in np.flatnonzero(sample.agents_mask):
        x, y, yw, length, width = sample.agents[a, [AgentColumn.X, AgentColumn.Y, AgentColumn.YAW, AgentColumn.LENGTH,
                                                    AgentColumn.WIDTH]]
        _box(ax, x, y, yw, length, width, color=c["agent_truth"], lw=0.8)
    _box(ax, 0.0, 0.0, 0.0, HIGHWAY_ENV_VEHICLE.length, HIGHWAY_ENV_VEHICLE.width, color=c["ego"], lw=1.5)
    ax.set_xlim(spec.y_range[1], spec.y_range[0])
    ax.set_ylim(spec.x_range[0], spec.x_range[1])
    ax.set_aspect("equal")
    ax.set_xlabel("y [m]  (left +, right -)")
    ax.set_ylabel("x [m]  (forward)")
    status = f"; hand-off {handoff.status.value}" if handoff is not None else ""
    heading = f"{scene_name(int(sample.scene))}, seed {int(sample.seed)}, t = {float(sample.time_s):.1f} s"
    ax.set_title(f"{heading}\n{title + ', ' if title else ''}command {COMMAND_NAMES[int(sample.command)]}{status}",
                 fontsize=9)
    ax.legend(handles=_legend_handles(handoff is not None), loc="lower left", fontsize=6.5, framealpha=0.85)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _legend_handles(with_handoff: bool) -> list:
    """One entry per kind drawn, in the figure's colours (proxies: the figure draws many lines per kind)."""
    from matplotlib.lines import Line2D

    c, label = KIND_COLOURS, KIND_LABELS
    handles = [Line2D([], [], color=c["network_plan"], lw=2.5, marker="o", ms=3, label=label["network_plan"]),
               Line2D([], [], color=c["other_intents"], lw=1, label=label["other_intents"]),
               Line2D([], [], color=c["ego"], lw=2.5, marker="s", ms=5, label=label["ego"])]
    if with_handoff:
        handles.append(Line2D([], [], color=c["handoff"], lw=1.8, label=label["handoff"]))
    handles += [Line2D([], [], color=c["agent_predicted"], lw=1.2, ls="--", marker="s", mfc="none",
                       label=f"{label['agent_predicted']} (score >= {DETECTION_SCORE})"),
                Line2D([], [], color=c["agent_truth"], lw=0, marker="s", mfc="none", label=label["agent_truth"]),
                Line2D([], [], color="#7f7f7f", lw=3, alpha=0.5, label="road edges (raster)")]
    return handles
