"""`cogad data show`: one sample as a PNG (raster, map, agents with futures, ego future)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cogad.perception.columns import AgentColumn
from cogad.safety.geometry import box_corners
from cogad.safety.types import VehicleParams
from cogad.sim.raster import BevSpec
from cogad.sim.road_map import MAP_CLASS_NAMES
from cogad.dataset.sample import DrivingSample
from cogad.sim.commands import COMMAND_NAMES
from cogad.sim.scenes import SCENES

SCENE_NAMES = tuple(SCENES)
MAP_COLOURS = {"divider": "#f5c542", "boundary": "#d62728", "centreline": "#7f7f7f"}


def render_sample_png(sample: DrivingSample, spec: BevSpec, path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = spec.channel_names
    history = len(spec.history_s)
    fig, axes = plt.subplots(1, 2, figsize=(11, 9), gridspec_kw={"width_ratios": [1, 1]})
    # Left: the network input. Static layers grey, agents over time from dark to bright.
    raster = sample.raster
    rgb = np.zeros((*raster.shape[1:], 3))
    rgb += 0.25 * raster[names.index("drivable")][..., None]
    rgb[..., 0] = np.maximum(rgb[..., 0], raster[names.index("boundary")])
    rgb[..., 2] = np.maximum(rgb[..., 2], 0.6 * raster[names.index("centreline")])
    for k, h in enumerate(spec.history_s):
        weight = (k + 1) / history
        rgb[..., 1] = np.maximum(rgb[..., 1], weight * raster[names.index(f"agents_t-{h:.1f}")])
        rgb[..., :2] = np.maximum(rgb[..., :2], 0.9 * weight * raster[names.index(f"dashes_t-{h:.1f}")][..., None])
    extent = (spec.y_range[1], spec.y_range[0], spec.x_range[0], spec.x_range[1])
    axes[0].imshow(rgb, extent=extent, interpolation="nearest")
    axes[0].set_title("network input (raster)\nagents & dashes: older darker")
    # Right: ground truth in the ego frame, same axes (forward up, left to the left).
    ax = axes[1]
    for pts, cls in zip(sample.map_points[sample.map_mask], sample.map_classes[sample.map_mask]):
        ax.plot(pts[:, 1], pts[:, 0], color=MAP_COLOURS[MAP_CLASS_NAMES[cls]], lw=1.2)
    for agent, fut, fmask in zip(sample.agents[sample.agents_mask], sample.agent_future[sample.agents_mask],
                                 sample.agent_future_mask[sample.agents_mask]):
        c = box_corners(agent[:2], agent[AgentColumn.YAW], agent[AgentColumn.LENGTH], agent[AgentColumn.WIDTH])
        ax.fill(c[:, 1], c[:, 0], color="#1f77b4", alpha=0.7)
        if fmask.any():
            ax.plot(fut[fmask, 1], fut[fmask, 0], ".-", color="#1f77b4", lw=0.8, ms=3)
    ego = box_corners(np.zeros(2), 0.0, VehicleParams().length, VehicleParams().width)
    ax.fill(ego[:, 1], ego[:, 0], color="#2ca02c")
    fut = sample.ego_future[sample.ego_future_mask]
    ax.plot(np.r_[0, fut[:, 1]], np.r_[0, fut[:, 0]], "o-", color="#2ca02c", lw=2, ms=4, label="ego future (GT)")
    ax.set_xlim(spec.y_range[1], spec.y_range[0])
    ax.set_ylim(*spec.x_range)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("y [m] (left is +)")
    ax.set_ylabel("x [m] (forward)")
    handles = [plt.Line2D([], [], color=c, label=n) for n, c in MAP_COLOURS.items()]
    ax.legend(handles=handles + [plt.Line2D([], [], color="#2ca02c", marker="o", label="ego future"),
                                 plt.Line2D([], [], color="#1f77b4", marker=".", label="agent futures")], loc="lower left", fontsize=8)
    speed, acc, yaw_rate = sample.ego_state
    ax.set_title(f"ground truth, ego frame\ncommand {COMMAND_NAMES[int(sample.command)]}, speed {speed:.1f} m/s")
    fig.suptitle(title or f"{SCENE_NAMES[int(sample.scene)]} seed {int(sample.seed)} t={float(sample.time_s):.1f} s")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
    return path

