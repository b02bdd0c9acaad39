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
        ax.plot(dense.t, getattr(dense, key)[0], color="tab:blue", label="raw (densified)")
        ax.plot(h["t"], h[key], color="tab:red", label=f"hand-off ({h['status']})")
        ax.set_ylabel(f"{label} [{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(out_dir: str | Path, open_loop: str | None = None, closed_loop: str | None = None,
                 plans: tuple[str, ...] = ()) -> Path:
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    lines = ["# CogAD planning stack: evaluation report", ""]
    if open_loop:
        result = json.loads(Path(open_loop).read_text())
        lines += ["## Open loop", "", f"Source: `{open_loop}` (checkpoint `{result.get('checkpoint', '?')}`). "
                  "L2 in metres, collisions in percent against the ground-truth agents; "
                  "`cogad_refined` is the safety layer's hand-off, `constant_velocity` the true ego speed held straight.",
                  "", format_table(result), ""]
    for k, plan_file in enumerate(plans):
        plan = json.loads(Path(plan_file).read_text())
        lines += [f"## Plan {k + 1}: {plan['split']} sample {plan['index']}", ""]
        figure = Path(plan_file).with_suffix(".png")
        if figure.exists():
            shutil.copy(figure, out / "figures" / f"plan_{k + 1}.png")
            lines += [f"![BEV plan](figures/plan_{k + 1}.png)", "",
                      "Top 3 modes of the most likely intent (purple), best mode of the top 10 intents (blue), "
                      "ground truth (green), hand-off (red), predicted agents and their most likely forecasts "
                      "(orange), ground-truth agents (black).", ""]
        profile_figure(plan, out / "figures" / f"profiles_{k + 1}.png")
        h = plan["handoff"]
        lines += [f"![profiles](figures/profiles_{k + 1}.png)", "",
                  f"Status `{h['status']}` ({', '.join(h['reasons']) or 'no reasons'}); selected candidate {h['selected']}; "
                  f"{len(h['t'])} points over {h['t'][-1]:.2f} s.", ""]
    if closed_loop:
        data = json.loads(Path(closed_loop).read_text())
        lines += ["## Closed loop", "", f"Source: `{closed_loop}`. DS: CARLA / Bench2Drive driving score (route "
                  "completion x 0.6 for a vehicle collision; leaving the road ends the episode and is counted as "
                  "off-road), completion against the distance the expert covers in the same scene and seed; comfort: share of 20-frame windows within the nuPlan bounds.", "",
                  format_summary(data["summary"]), ""]
    path = out / "report.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
    return path
