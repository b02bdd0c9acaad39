"""`cogad data generate`: parallel, deterministic, resumable recording of expert driving."""
from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import asdict, dataclass, field
from pathlib import Path


from cogad.dataset.keyframes import episode_samples
from cogad.sim.raster import BevSpec
from cogad.sim.recorder import AGENT_CLASS_NAMES, StateColumn, SteeringNoise, StopNoise, record_episode
from cogad.sim.road_map import MAP_CLASS_NAMES
from cogad.dataset.sample import SAMPLE_FIELDS, SampleLayout
from cogad.sim.commands import COMMAND_NAMES, ROUTE_POINT_DISTANCES_M
from cogad.sim.scenes import SCENES, SIM_DT_S, scene_spec
from cogad.dataset.shards import (
    MANIFEST_NAME, RASTER_FILE, SCHEMA_VERSION, DatasetError, empty_columns, read_shard_meta,
    remove_partial_shards, shard_dir, stack_samples, write_json_atomic, write_shard,
)

# The default seed blocks of the splits: a split may hold up to 1e6 episodes per scene before its
# block meets the next. Explicit ranges (GeneratorConfig.seeds) may lie anywhere but never overlap.
SPLIT_SEED_BASE = {"train": 0, "val": 1_000_000, "test": 2_000_000}
SPLIT_SEED_SPAN = 1_000_000


def samples_per_episode(scene: str, layout: SampleLayout = SampleLayout()) -> int:
    """Keyframes an episode of the scene yields when the expert completes it."""
    from cogad.dataset.keyframes import KEYFRAME_PERIOD_S
    from cogad.sim.scenes import FIRST_KEYFRAME_S

    usable = scene_spec(scene).duration_s - FIRST_KEYFRAME_S - layout.future_steps * layout.future_dt_s
    return int(round(usable / KEYFRAME_PERIOD_S)) + 1


def parse_seed_range(text: str) -> tuple[int, int]:
    """'A-B' (inclusive, A <= B) or a single seed 'A' -> (A, B)."""
    parts = str(text).strip().split("-")
    try:
        if len(parts) == 1:
            first = last = int(parts[0])
        elif len(parts) == 2:
            first, last = int(parts[0]), int(parts[1])
        else:
            raise ValueError
    except ValueError:
        raise ValueError(f"a seed range is FIRST-LAST with non-negative integers (for example 2000000-2000099), "
                         f"got {text!r}") from None
    if first < 0 or last < first:
        raise ValueError(f"a seed range needs 0 <= FIRST <= LAST, got {text!r}")
    return first, last


@dataclass(frozen=True)
class GeneratorConfig:
    """What a dataset is made of.

    seeds: for each split, the inclusive range (first, last) of episode seeds recorded in every scene.
    The ranges of different splits must not overlap, so that no test episode is ever trained on.
    balance_scenes: scenes whose episodes are shorter get proportionally more seeds (counted on from
    the range's first seed) so that every scene contributes about as many samples as the longest one.
    steering_noise: perturbs the expert's steering in the training split only (recovery data,
    SteeringNoise); validation and test record the expert as it drives, so that their figures stay
    comparable with any other dataset's.
    stop_noise: a forced stop of the expert, in a second run of each training episode only (StopNoise).
    """

    scenes: tuple[str, ...] = tuple(SCENES)
    seeds: dict = field(default_factory=lambda: default_seed_ranges({"train": 40, "val": 4, "test": 4}))
    density: float = 1.0
    episodes_per_shard: int = 4
    bev: BevSpec = BevSpec()
    layout: SampleLayout = SampleLayout()
    balance_scenes: bool = False
    steering_noise: SteeringNoise = SteeringNoise()
    stop_noise: StopNoise = StopNoise()

    def validate(self) -> None:
        if not self.scenes:
            raise ValueError("at least one scene is needed")
        for scene in self.scenes:
            scene_spec(scene)
        ranges = []
        for split, (first, last) in self.seeds.items():
            if split not in SPLIT_SEED_BASE:
                raise ValueError(f"unknown split {split!r}; valid splits: {', '.join(SPLIT_SEED_BASE)}")
            if not (isinstance(first, int) and isinstance(last, int)) or first < 0 or last < first - 1:
                raise ValueError(f"the seeds of split {split!r} must be a range 0 <= first <= last (or empty: "
                                 f"last = first - 1), got {first}-{last}")
            for scene in self.scenes:
                lo, hi = self.scene_seeds(split, scene)
                if hi >= lo:
                    ranges.append((lo, hi, split))
        ranges.sort()
        for (lo_a, hi_a, split_a), (lo_b, hi_b, split_b) in zip(ranges, ranges[1:]):
            if split_a != split_b and lo_b <= hi_a:
                raise ValueError(f"the seeds of splits {split_a!r} ({lo_a}-{hi_a}) and {split_b!r} ({lo_b}-{hi_b}) "
                                 f"overlap; give every split its own range")
        if self.episodes_per_shard < 1:
            raise ValueError(f"episodes_per_shard must be >= 1, got {self.episodes_per_shard}")
        if not 0.05 <= self.density <= 5.0:
            raise ValueError(f"density must be in [0.05, 5.0], got {self.density}")
        self.bev.validate()
        self.layout.validate()
        self.steering_noise.validate()
        self.stop_noise.validate()

    def scene_seeds(self, split: str, scene: str) -> tuple[int, int]:
        """The inclusive seed range of one scene in one split (widened for balance when asked)."""
        first, last = self.seeds[split]
        count = last - first + 1
        if self.balance_scenes and count > 0:
            longest = max(samples_per_episode(s, self.layout) for s in self.scenes)
            count = int(round(count * longest / samples_per_episode(scene, self.layout)))
        return first, first + count - 1

    def content_key(self) -> dict:
        """What must match for a folder to be resumed (seed ranges may grow)."""
        key = {"density": self.density, "episodes_per_shard": self.episodes_per_shard,
               "bev": asdict(self.bev), "layout": asdict(self.layout), "balance_scenes": self.balance_scenes}
        if self.steering_noise.active:  # absent when off, so that datasets written before it still resume
            key["steering_noise"] = asdict(self.steering_noise)
        if self.stop_noise.active:
            key["stop_noise"] = asdict(self.stop_noise)
        return key

    def to_json(self) -> dict:
        return {**self.content_key(), "scenes": list(self.scenes),
                "seeds": {split: list(r) for split, r in self.seeds.items()},
                "scene_seeds": {split: {scene: list(self.scene_seeds(split, scene)) for scene in self.scenes}
                                for split in self.seeds}}


def default_seed_ranges(episodes: dict[str, int]) -> dict[str, tuple[int, int]]:
    """Episodes per split counted from the split's base seed (train 0.., val 1 000 000.., test 2 000 000..)."""
    return {split: (SPLIT_SEED_BASE[split], SPLIT_SEED_BASE[split] + int(n) - 1) for split, n in episodes.items()}


@dataclass(frozen=True)
class ShardJob:
    root: str
    split: str
    scene: str
    index: int
    seeds: tuple[int, ...]
    config: GeneratorConfig

    @property
    def directory(self) -> Path:
        return shard_dir(Path(self.root), self.split, self.scene, self.index)


def plan_jobs(root: Path, config: GeneratorConfig) -> list[ShardJob]:
    jobs = []
    for split in config.seeds:
        for scene in config.scenes:
            first, last = config.scene_seeds(split, scene)
            for index, start in enumerate(range(first, last + 1, config.episodes_per_shard)):
                seeds = tuple(range(start, min(start + config.episodes_per_shard, last + 1)))
                jobs.append(ShardJob(str(root), split, scene, index, seeds, config))
    return jobs


def _column_template(config: GeneratorConfig) -> dict[str, tuple[tuple[int, ...], str]]:
    lay, bev = config.layout, config.bev
    t, a, m = lay.future_steps, lay.max_agents, lay.max_map_elements
    return {
        RASTER_FILE: ((bev.num_channels, bev.height * bev.width // 8), "uint8"),
        "command": ((), "int8"), "route_points": ((len(ROUTE_POINT_DISTANCES_M), 2), "float32"),
        "ego_future": ((t, 3), "float32"), "ego_future_mask": ((t,), "bool"),
        "ego_state": ((3,), "float32"), "agents": ((a, 7), "float32"), "agents_mask": ((a,), "bool"),
        "agents_nearby_mask": ((a,), "bool"),
        "agent_future": ((a, t, 3), "float32"), "agent_future_mask": ((a, t), "bool"),
        "map_points": ((m, lay.points_per_element, 2), "float32"), "map_classes": ((m,), "int8"),
        "map_mask": ((m,), "bool"), "scene": ((), "int8"), "seed": ((), "int64"), "time_s": ((), "float32"),
    }


STOP_RUN_SUFFIX = "_after_stop"  # a stop-noise run rejected: its episode's first run is still kept
REVERSING_MPS = -0.1  # [m/s] a stop-noise run whose expert goes slower than this is kept out


def _may_stop(log, stops: StopNoise) -> bool:
    """Whether a run with the forced stop can differ from this one: the stop is due
    StopNoise.EARLIEST_S in at the earliest and waits for the expert to be slow, and until it the two
    runs are the same (a highway episode at 20-30 m/s is not recorded twice for nothing)."""
    first = int(round(stops.EARLIEST_S / SIM_DT_S))
    return bool((log.states[first:, 0, StateColumn.SPEED] < stops.below_speed_mps).any())


def run_job(job: ShardJob) -> dict:
    """Record every episode of one shard and write the shard. Returns its meta. With stop noise, a
    training episode is recorded a second time with the forced stop, and that run adds its keyframes
    from the stop on (StopNoise); a second run that crashes, leaves the road or reverses is counted
    apart ("crash_after_stop") and leaves the first run's samples in."""
    samples, rejected, episodes = [], {}, []
    train = job.split == "train"
    steering = job.config.steering_noise if train else SteeringNoise()
    for seed in job.seeds:
        log = record_episode(job.scene, seed, job.config.density, noise=steering)
        if log.outcome != "ok":
            rejected[log.outcome] = rejected.get(log.outcome, 0) + 1
            continue
        new = episode_samples(log, job.config.bev, job.config.layout)
        episode = {"seed": seed, "samples": len(new)}
        if train and job.config.stop_noise.active and _may_stop(log, job.config.stop_noise):
            stop_log = record_episode(job.scene, seed, job.config.density, noise=steering, stops=job.config.stop_noise)
            # highway-env's IDM reverses a car stopped closer to its leader than its minimum gap: the
            # expert never backs up, so such a run shows nothing a planner should learn
            outcome = "reversed" if (stop_log.states[:, 0, StateColumn.SPEED] < REVERSING_MPS).any() else stop_log.outcome
            if outcome != "ok":
                key = outcome + STOP_RUN_SUFFIX
                rejected[key] = rejected.get(key, 0) + 1
            else:
                branch = episode_samples(stop_log, job.config.bev, job.config.layout, after_first_stop=True)
                episode["samples_after_stop"] = len(branch)
                new += branch
        episodes.append(episode)
        samples += new
    bev = job.config.bev
    columns = stack_samples(samples, (bev.num_channels, bev.height, bev.width)) if samples else empty_columns(_column_template(job.config))
    meta = {"split": job.split, "scene": job.scene, "index": job.index, "seeds": list(job.seeds),
            "samples": len(samples), "episodes": episodes, "rejected": rejected}
    return write_shard(job.directory, columns, meta)


def _is_done(job: ShardJob) -> bool:
    meta = read_shard_meta(job.directory)
    return meta is not None and meta.get("seeds") == list(job.seeds)


def build_manifest(root: Path, config: GeneratorConfig, jobs: list[ShardJob]) -> dict:
    """The manifest, derived from the complete shards on disk (so it can always be rebuilt)."""
    shards, splits = [], {}
    for job in jobs:
        meta = read_shard_meta(job.directory)
        if meta is None or meta.get("seeds") != list(job.seeds):
            continue
        shards.append({"path": str(job.directory.relative_to(root)), "split": job.split, "scene": job.scene,
                       "index": job.index, "samples": meta["samples"], "episodes": len(meta["episodes"]),
                       "rejected": meta["rejected"]})
        entry = splits.setdefault(job.split, {"samples": 0, "episodes": 0, "rejected": {}, "per_scene": {}})
        entry["samples"] += meta["samples"]
        entry["episodes"] += len(meta["episodes"])
        entry["per_scene"][job.scene] = entry["per_scene"].get(job.scene, 0) + meta["samples"]
        for reason, n in meta["rejected"].items():
            entry["rejected"][reason] = entry["rejected"].get(reason, 0) + n
    return {
        "schema_version": SCHEMA_VERSION,
        "generator": config.to_json(),
        "channel_names": list(config.bev.channel_names),
        "fields": list(SAMPLE_FIELDS),
        "class_names": {"command": list(COMMAND_NAMES), "map": list(MAP_CLASS_NAMES),
                        "agent": list(AGENT_CLASS_NAMES), "scene": list(SCENES)},
        "split_seed_ranges": {split: {scene: list(config.scene_seeds(split, scene)) for scene in config.scenes}
                              for split in config.seeds},
        "complete": len(shards) == len(jobs),
        "splits": splits,
        "shards": shards,
    }


def _check_resumable(root: Path, config: GeneratorConfig) -> None:
    path = root / MANIFEST_NAME
    if not path.exists():
        return
    try:
        old = json.loads(path.read_text())
    except ValueError:
        return  # rebuilt from the shards below
    if old.get("schema_version") != SCHEMA_VERSION:
        raise DatasetError(f"{path}: schema version {old.get('schema_version')} differs from {SCHEMA_VERSION}; "
                           f"generate into a new --out folder")
    previous = {k: old.get("generator", {}).get(k) for k in config.content_key()}
    wanted = json.loads(json.dumps(config.content_key()))
    if previous != wanted:
        diff = [k for k in wanted if previous.get(k) != wanted[k]]
        raise DatasetError(f"{root}: was generated with different settings ({', '.join(diff)}); "
                           f"use another --out folder or the original settings to resume")


def generate(root: Path, config: GeneratorConfig, workers: int = 2, progress: bool = True) -> dict:
    """Generate (or resume) a dataset in root. Returns the manifest."""
    from tqdm import tqdm

    config.validate()
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    _check_resumable(root, config)
    remove_partial_shards(root)
    jobs = plan_jobs(root, config)
    todo = [job for job in jobs if not _is_done(job)]
    write_json_atomic(root / MANIFEST_NAME, build_manifest(root, config, jobs))
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="shard", desc="generate", disable=not progress)
    if todo:
        if workers <= 1:
            results = map(run_job, todo)
            pool = None
        else:
            pool = mp.get_context("spawn").Pool(min(workers, len(todo)))
            results = pool.imap_unordered(run_job, todo)
        try:
            for meta in results:
                bar.update(1)
                bar.set_postfix(samples=meta["samples"], rejected=sum(meta["rejected"].values()))
                write_json_atomic(root / MANIFEST_NAME, build_manifest(root, config, jobs))
        finally:
            if pool is not None:
                pool.terminate()
                pool.join()
    bar.close()
    manifest = build_manifest(root, config, jobs)
    write_json_atomic(root / MANIFEST_NAME, manifest)
    return manifest


def rejected_total(manifest: dict) -> dict[str, int]:
    """The episodes kept out, by reason, over every split (a rejected stop-noise run keeps its episode)."""
    total: dict[str, int] = {}
    for entry in manifest["splits"].values():
        for reason, n in entry["rejected"].items():
            if not reason.endswith(STOP_RUN_SUFFIX):
                total[reason] = total.get(reason, 0) + n
    return total


def describe(manifest: dict) -> str:
    lines = []
    for split, entry in manifest["splits"].items():
        scenes = ", ".join(f"{k} {v}" for k, v in entry["per_scene"].items())
        rej = ", ".join(f"{k} {v}" for k, v in entry["rejected"].items()) or "none"
        lines.append(f"{split}: {entry['samples']} samples from {entry['episodes']} episodes ({scenes}); rejected episodes "
                     f"(or their runs with forced stops): {rej}")
    return "\n".join(lines)


__all__ = ["GeneratorConfig", "generate", "plan_jobs", "run_job", "describe", "rejected_total", "SPLIT_SEED_BASE",
           "default_seed_ranges", "parse_seed_range", "samples_per_episode"]
