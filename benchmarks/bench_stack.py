"""Stack latency per closed-loop tick on this machine: the network, the conversion to safety inputs
(with the sensor occupancy), each safety-layer stage, and the controller, median and p99, for
cogad-safe; cogad-raw (network, densify, controller) and constant velocity are measured in the same
run as references. Target: cogad-safe's whole tick p99 under 100 ms with the `small` preset, so that
the stack keeps a 10 Hz loop. The simulator's own work (rendering the sensor raster, stepping the
traffic) is timed apart: it is not part of the stack.

The ticks are real: highway-env episodes on test seeds, driven by the planner being measured.
"""
from __future__ import annotations

import os
import platform

import numpy as np
import torch

from cogad.evaluation.closed_loop.runner import EpisodeSpec, run_episode
from cogad.model.backends import is_onnx, resolve_device
from cogad.safety.config import REAL_TIME_BUDGET_S

TARGET_P99_MS = 100.0
PLANNERS = ("cogad-safe", "cogad-raw", "constant-velocity")
SIMULATOR_PARTS = {"simulator_observe": "render_and_observe", "simulator_step": "traffic_step"}
# the order of the table; stages absent from a tick (e.g. no fallback) count only where they ran, and
# a stage not named here is listed after the others rather than left out
STAGES = ("network", "safety_inputs", "validate", "lane_twins", "densify", "screen", "road", "score", "continuation",
          "refine_qp", "refine_ruckig", "refine_mpc", "verify", "previous_plan", "fallback", "controller", "tick")


def _stats(values) -> dict:
    a = np.asarray(values, float) * 1e3
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max()), "n": int(len(a))}


def run(checkpoint: str, scenes=("highway", "merge", "intersection"), seed: int = 2_000_000, max_ticks: int = 150,
        time_budget_s: float = REAL_TIME_BUDGET_S, markdown: str | None = None, device: str = "auto") -> dict:
    """checkpoint: a checkpoint folder or an .onnx export (its network then runs in onnxruntime)."""
    figures: dict = {}
    dev = str(resolve_device(device))
    for name in PLANNERS:
        timings: dict[str, list[float]] = {}
        statuses: dict[str, int] = {}
        for scene in scenes:
            # the closed-loop evaluation's own episode loop, planner and controller, cut at max_ticks
            spec = EpisodeSpec(name, scene, seed, str(checkpoint), time_budget_s=time_budget_s, device=dev)
            for status, count in run_episode(spec, max_ticks=max_ticks, tick_timings=timings)["statuses"].items():
                statuses[status] = statuses.get(status, 0) + count
        simulator = {SIMULATOR_PARTS[k]: timings.pop(k) for k in SIMULATOR_PARTS}
        for summary_only in ("total", "planner"):
            timings.pop(summary_only, None)
        figures[name] = {"ticks": len(timings["tick"]), "statuses": statuses,
                         "stages": {k: _stats(v) for k, v in timings.items()},
                         "simulator": {k: _stats(v) for k, v in simulator.items()}}
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__} " \
              f"({torch.get_num_threads()} threads), Python {platform.python_version()}"
    safe = figures["cogad-safe"]
    lines = [f"machine: {machine}", f"network {checkpoint} on {dev}" + (" (onnxruntime)" if is_onnx(checkpoint) else ""),
             f"scenes {', '.join(scenes)}, seed {seed}, up to {max_ticks} ticks each; "
             f"safety budget {1e3 * time_budget_s:.0f} ms", "",
             "| stage | cogad-safe median ms | p99 ms | ticks that ran it | cogad-raw median | p99 | constant velocity median | p99 |",
             "|---|---|---|---|---|---|---|---|"]
    seen = {stage for name in PLANNERS for stage in figures[name]["stages"]}
    for stage in STAGES[:-1] + tuple(sorted(seen - set(STAGES))) + STAGES[-1:]:
        cells = []
        for name in PLANNERS:
            st = figures[name]["stages"].get(stage)
            cells += [f"{st['median_ms']:.2f}", f"{st['p99_ms']:.2f}"] if st else ["-", "-"]
            if name == "cogad-safe":
                cells.append(f"{st['n']}/{safe['ticks']}" if st else "-")
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    for part, st in safe["simulator"].items():
        lines.append(f"| (simulator) {part} | {st['median_ms']:.2f} | {st['p99_ms']:.2f} | | | | | |")
    tick = safe["stages"]["tick"]
    raw_tick = figures["cogad-raw"]["stages"]["tick"]
    figures["target_p99_ms"] = TARGET_P99_MS
    figures["target_met"] = tick["p99_ms"] < TARGET_P99_MS
    figures["safe_over_raw_median"] = tick["median_ms"] / raw_tick["median_ms"]
    lines += ["", f"cogad-safe statuses: {safe['statuses']}",
              f"cogad-safe tick: median {tick['median_ms']:.1f} ms, p99 {tick['p99_ms']:.1f} ms, max {tick['max_ms']:.1f} ms "
              f"({figures['safe_over_raw_median']:.1f}x cogad-raw's median of {raw_tick['median_ms']:.1f} ms); "
              f"target p99 < {TARGET_P99_MS:.0f} ms -> {'met' if figures['target_met'] else 'missed'}"]
    text = "\n".join(lines)
    print(text)
    figures["machine"] = machine
    if markdown:
        with open(markdown, "w") as fh:
            fh.write(text + "\n")
    return figures
