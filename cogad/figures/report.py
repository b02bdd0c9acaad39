"""`cogad report`: evaluation JSON to a Markdown report with figures.

Inputs are the files the other commands write: `cogad eval open-loop --out`, `cogad eval closed-loop`
(its summary.json), `cogad plan --out` (with its --figure PNG beside it). Each section appears when its
input is given.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cogad.evaluation.closed_loop.runner import format_summary  # noqa: E402
from cogad.evaluation.open_loop.evaluator import format_table  # noqa: E402
from cogad.dataset.sample import EgoStateColumn  # noqa: E402
from cogad.figures.colours import KIND_COLOURS  # noqa: E402
from cogad.sim.scenes import scene_name  # noqa: E402
from cogad.stack.inputs import densify_plan  # noqa: E402



def profile_figure(plan: dict, path: Path) -> Path:
    """Speed, acceleration, jerk and curvature of the raw network plan (densified from the current
    state) against the refined hand-off."""
    raw = np.asarray(plan["raw"]["xy"], float)
    speed0 = float(plan["ego_state"][EgoStateColumn.SPEED])
    dense = densify_plan(raw, speed0, 0.05)
    h = plan["handoff"]
    fig, axes = plt.subplots(4, 1, figsize=(6, 8), sharex=True)
    for ax, key, label, unit in zip(axes, ("speed", "accel", "jerk", "curvature"),
                                    ("speed", "acceleration", "jerk", "curvature"), ("m/s", "m/s²", "m/s³", "1/m")):
        ax.plot(dense.t, getattr(dense, key)[0], color=KIND_COLOURS["network_plan"], label="network plan (densified)")
        ax.plot(h["t"], h[key], color=KIND_COLOURS["handoff"], label=f"hand-off ({h['status']})")
        ax.set_ylabel(f"{label} [{unit}]")
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))  # curvatures of 1e-4 keep short labels
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{plan['split']} sample {plan['index']}: {scene_name(plan['scene'])}, seed {plan['seed']}, "
                      f"t = {plan['time_s']:.1f} s", fontsize=9)
    axes[-1].set_xlabel("t [s] from now")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _gifs(summary_file: Path) -> list[Path]:
    """The closed-loop run's GIFs (`cogad eval closed-loop --record N` writes them beside summary.json)."""
    return sorted(summary_file.parent.glob("*.gif"))


def write_report(out_dir: str | Path, open_loop: str | None = None, closed_loop: str | None = None,
                 plans: tuple[str, ...] = ()) -> Path:
    """report.md in out_dir, with its figures (and the closed-loop GIFs) copied into out_dir/figures.
    Every table stands in a block of its own and every value that was not measured reads n/a, with
    the reason under the table."""
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    lines = ["# CogAD planning stack: evaluation report", ""]
    if open_loop:
        result = json.loads(Path(open_loop).read_text())
        lines += ["## Open loop", "", f"Source: `{open_loop}` (checkpoint `{result.get('checkpoint', '?')}`). "
                  "L2 in metres, collisions in percent against the recorded agents (the simulator's car box); "
                  "`cogad_refined` is the safety layer's hand-off, `constant_velocity` the true ego speed held "
                  "straight, `constant_velocity_raster_speed` the speed read off the raster.",
                  "", format_table(result), ""]
    for k, plan_file in enumerate(plans):
        plan = json.loads(Path(plan_file).read_text())
        lines += [f"## Plan {k + 1}: {plan['split']} sample {plan['index']} ({scene_name(plan['scene'])}, seed {plan['seed']}, "
                  f"t = {plan['time_s']:.1f} s)", ""]
        figure = Path(plan_file).with_suffix(".png")
        if figure.exists():
            shutil.copy(figure, out / "figures" / f"plan_{k + 1}.png")
            lines += [f"![BEV plan of {plan['split']} sample {plan['index']}](figures/plan_{k + 1}.png)", "",
                      "Forward is up and left is left (y grows to the left). The legend names every kind of line "
                      "and box; the colours are the same in every figure of this report.", ""]
        profile_figure(plan, out / "figures" / f"profiles_{k + 1}.png")
        h = plan["handoff"]
        lines += [f"![speed, acceleration, jerk and curvature profiles](figures/profiles_{k + 1}.png)", "",
                  f"- hand-off status: `{h['status']}`", f"- reasons: {', '.join(h['reasons']) or 'none'}",
                  f"- selected candidate: {h['selected']}",
                  f"- {len(h['t'])} points over {h['t'][-1]:.2f} s", ""]
    if closed_loop:
        data = json.loads(Path(closed_loop).read_text())
        lines += ["## Closed loop", "", f"Source: `{closed_loop}`. DS: CARLA / Bench2Drive driving score (route "
                  "completion x 0.6 for a vehicle collision; leaving the road ends the episode and is counted as "
                  "off-road), completion against the distance the expert covers in the same scene and seed; "
                  "comfortable windows: share of 20-frame windows within nuPlan's bounds; nuPlan comfortable: "
                  "nuPlan's whole-episode verdict. `docs/metrics.md` defines each.",
                  format_summary(data["summary"]), ""]
        gifs = _gifs(Path(closed_loop))
        if gifs:
            (out / "figures" / "episodes").mkdir(exist_ok=True)
            lines += ["### Recorded episodes", "",
                      "Each GIF plays in real time (one frame per 0.1 s tick), forward up, with square pixels (3 px a metre).", ""]
            for gif in gifs:
                shutil.copy(gif, out / "figures" / "episodes" / gif.name)
                lines += [f"![{gif.stem}](figures/episodes/{gif.name})", "", f"`{gif.stem}`", ""]
    path = out / "report.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
    return path
