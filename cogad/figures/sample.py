"""`cogad data show`: one sample as a PNG (raster, map, agents with futures, ego future)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cogad.figures.colours import KIND_COLOURS, KIND_LABELS, rgb
from cogad.perception.columns import AgentColumn
from cogad.safety.geometry import box_corners
from cogad.safety.types import VehicleParams
from cogad.sim.raster import BevSpec
from cogad.sim.road_map import MAP_CLASS_NAMES
from cogad.dataset.sample import DrivingSample
from cogad.sim.commands import COMMAND_NAMES
from cogad.sim.scenes import scene_name

MAP_COLOURS = {name: KIND_COLOURS[name] for name in MAP_CLASS_NAMES}


def render_sample_png(sample: DrivingSample, spec: BevSpec, path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = spec.channel_names
    history = len(spec.history_s)
    fig, axes = plt.subplots(1, 2, figsize=(11, 9), gridspec_kw={"width_ratios": [1, 1]})
    # Left: the network input, each layer in its kind's colour; agents and dashes over time, older fainter.
    raster = sample.raster
    image = np.ones((*raster.shape[1:], 3))

    def paint(layer, kind: str, weight: float = 1.0):
        colour = np.asarray(rgb(kind), float) / 255.0
        mask = raster[names.index(layer)].astype(bool)
        image[mask] = (1 - weight) * image[mask] + weight * colour

    paint("drivable", "drivable")
    paint("centreline", "centreline")
    for k, h in enumerate(spec.history_s):  # oldest first, so that the newest lies on top
        weight = 0.35 + 0.65 * (k + 1) / history
        paint(f"dashes_t-{h:.1f}", "divider", weight)
        paint(f"agents_t-{h:.1f}", "agent_truth", weight)
    paint("boundary", "boundary")
    extent = (spec.y_range[1], spec.y_range[0], spec.x_range[0], spec.x_range[1])
    axes[0].imshow(image, extent=extent, interpolation="nearest")
    axes[0].set_title("network input (raster)\nagents and dashes: older fainter")
    axes[0].set_xlabel("y [m]  (left +, right -)")
    axes[0].set_ylabel("x [m]  (forward)")
    # Right: ground truth in the ego frame, same axes (forward up, left to the left).
    ax = axes[1]
    for pts, cls in zip(sample.map_points[sample.map_mask], sample.map_classes[sample.map_mask]):
        ax.plot(pts[:, 1], pts[:, 0], color=MAP_COLOURS[MAP_CLASS_NAMES[cls]], lw=1.2)
    for agent, fut, fmask in zip(sample.agents[sample.agents_mask], sample.agent_future[sample.agents_mask],
                                 sample.agent_future_mask[sample.agents_mask]):
        c = box_corners(agent[:2], agent[AgentColumn.YAW], agent[AgentColumn.LENGTH], agent[AgentColumn.WIDTH])
        ax.fill(c[:, 1], c[:, 0], color=KIND_COLOURS["agent_truth"], alpha=0.7)
        if fmask.any():
            ax.plot(fut[fmask, 1], fut[fmask, 0], ".-", color=KIND_COLOURS["agent_truth"], lw=0.8, ms=3)
    ego = box_corners(np.zeros(2), 0.0, VehicleParams().length, VehicleParams().width)
    ax.fill(ego[:, 1], ego[:, 0], color=KIND_COLOURS["ego"])
    fut = sample.ego_future[sample.ego_future_mask]
    ax.plot(np.r_[0, fut[:, 1]], np.r_[0, fut[:, 0]], "o-", color=KIND_COLOURS["ego"], lw=2, ms=4)
    ax.set_xlim(spec.y_range[1], spec.y_range[0])
    ax.set_ylim(*spec.x_range)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("y [m]  (left +, right -)")
    ax.set_ylabel("x [m] (forward)")
    handles = [plt.Line2D([], [], color=c, label=n) for n, c in MAP_COLOURS.items()]
    ax.legend(handles=handles + [plt.Line2D([], [], color=KIND_COLOURS["ego"], marker="o", label=KIND_LABELS["ego"]),
                                 plt.Line2D([], [], color=KIND_COLOURS["agent_truth"], marker=".",
                                            label=f"{KIND_LABELS['agent_truth']}, with futures")],
              loc="lower left", fontsize=8)
    speed, acc, yaw_rate = sample.ego_state
    ax.set_title(f"ground truth, ego frame\ncommand {COMMAND_NAMES[int(sample.command)]}, speed {speed:.1f} m/s")
    fig.suptitle(title or f"{scene_name(int(sample.scene))} seed {int(sample.seed)} t={float(sample.time_s):.1f} s")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
    return path

