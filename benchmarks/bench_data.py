"""Data-generation speed: samples per second per worker, and the time a 20 000-sample set takes.

Per worker: one process records, renders and writes whole shards of the highway scene (20 vehicles)
and of the intersection scene; the simulation alone is timed beside it as the reference, so the
share the renderer adds is visible. End to end: `generate` over all five scenes with the given
workers, which is what a user runs.
"""
from __future__ import annotations

import platform
import tempfile
import time
from pathlib import Path

from cogad.dataset.generate import GeneratorConfig, ShardJob, generate, run_job, default_seed_ranges
from cogad.sim.recorder import record_episode

TARGET_SAMPLES = 20_000
TARGET_MINUTES = 30.0


def _per_worker(scene: str, episodes: int, root: Path) -> dict:
    config = GeneratorConfig(scenes=(scene,), seeds=default_seed_ranges({"train": episodes}), episodes_per_shard=episodes)
    seeds = tuple(range(100, 100 + episodes))  # benchmark seeds, outside every default split's first seeds
    start = time.perf_counter()
    for seed in seeds:
        record_episode(scene, seed)
    sim_s = time.perf_counter() - start
    start = time.perf_counter()
    meta = run_job(ShardJob(str(root), "train", scene, 0, seeds, config))
    total_s = time.perf_counter() - start
    return {"scene": scene, "episodes": episodes, "samples": meta["samples"], "seconds": total_s,
            "samples_per_s": meta["samples"] / total_s, "sim_only_s": sim_s, "render_share": 1.0 - sim_s / total_s}


def run(episodes: int = 3, workers: int = 2, markdown: str | None = None) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scene in ("highway", "intersection"):
            rows.append(_per_worker(scene, episodes, Path(tmp) / scene))
        config = GeneratorConfig(seeds=default_seed_ranges({"train": episodes}), episodes_per_shard=1)
        start = time.perf_counter()
        manifest = generate(Path(tmp) / "all", config, workers=workers, progress=False)
        seconds = time.perf_counter() - start
    samples = manifest["splits"]["train"]["samples"]
    rate = samples / seconds
    minutes_20k = TARGET_SAMPLES / rate / 60.0
    lines = [
        f"machine: {platform.processor() or platform.machine()}, {__import__('os').cpu_count()} cores, Python {platform.python_version()}",
        "",
        "| measurement | samples | seconds | samples/s | simulation alone [s] | renderer+writing share |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| per worker, {r['scene']} ({r['episodes']} episodes) | {r['samples']} | {r['seconds']:.2f} | "
                     f"{r['samples_per_s']:.1f} | {r['sim_only_s']:.2f} | {100 * r['render_share']:.0f} % |")
    lines.append(f"| end to end, 5 scenes x {episodes} episodes, {workers} workers | {samples} | {seconds:.2f} | {rate:.1f} | - | - |")
    lines.append("")
    verdict = "meets" if minutes_20k < TARGET_MINUTES else "MISSES"
    lines.append(f"20 000 samples at the end-to-end rate: {minutes_20k:.1f} min ({verdict} the {TARGET_MINUTES:.0f} min target)")
    text = "\n".join(lines)
    print(text)
    if markdown:
        Path(markdown).write_text(text + "\n")
    return rows
