"""`cogad data`: record expert driving into shards, summarise them, render one sample."""
from __future__ import annotations

import argparse
from pathlib import Path

from cogad.cli.common import (ALLOW_INCOMPLETE_HELP, EXIT_OK, UsageError, add_command, all_scenes, non_negative_int,
                              output_file, output_folder, positive_int, scene_list)
from cogad.sim.raster import BEV_PRESETS


def generate_dataset(out: str | Path, scenes: tuple[str, ...], seeds: dict[str, tuple[int, int]], density: float = 1.0,
                     episodes_per_shard: int = 4, workers: int = 2, bev: str = "highway", balance_scenes: bool = False,
                     quiet: bool = False, steering_noise: float = 0.0, stop_noise: float = 0.0) -> Path:
    """Records the episodes (resuming a partly written dataset) and prints what was kept; returns the folder.
    seeds: the inclusive seed range of each split; bev: a BEV preset name; steering_noise: the peak
    perturbation [rad] of the expert's steering in the training split (0: none); stop_noise: the time
    [s] by which a forced stop of the expert is due in each training episode (0: none)."""
    from cogad.dataset.generate import GeneratorConfig, describe, generate, rejected_total
    from cogad.sim.raster import bev_preset
    from cogad.sim.recorder import SteeringNoise, StopNoise

    try:
        config = GeneratorConfig(scenes=scenes, seeds=seeds, density=density, episodes_per_shard=episodes_per_shard,
                                 bev=bev_preset(bev), balance_scenes=balance_scenes,
                                 steering_noise=SteeringNoise(peak_rad=steering_noise),
                                 stop_noise=StopNoise(due_by_s=stop_noise))
        config.validate()
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if not any(config.scene_seeds(split, scene)[1] >= config.scene_seeds(split, scene)[0]
               for split in seeds for scene in scenes):
        raise UsageError("nothing to record: every split has zero episodes; pass --train/--val/--test counts or "
                         "--train-seeds/--val-seeds/--test-seeds ranges")
    manifest = generate(Path(out), config, workers=workers, progress=not quiet)
    print(describe(manifest))
    rejected = rejected_total(manifest)
    print(f"episodes kept out (expert crashed or left the road): {sum(rejected.values())} {rejected or ''}".rstrip())
    print(f"manifest: {Path(out) / 'manifest.json'}")
    return Path(out)


def split_seed_range(text: str) -> tuple[int, int]:
    from cogad.dataset.generate import parse_seed_range

    try:
        return parse_seed_range(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def split_seed_ranges(args) -> dict[str, tuple[int, int]]:
    """Each split's range: --SPLIT-seeds when given, else --SPLIT episodes from the split's base seed."""
    from cogad.dataset.generate import SPLIT_SEED_BASE, default_seed_ranges

    ranges = default_seed_ranges({split: getattr(args, split) for split in SPLIT_SEED_BASE})
    for split in SPLIT_SEED_BASE:
        if getattr(args, f"{split}_seeds") is not None:
            ranges[split] = getattr(args, f"{split}_seeds")
    return ranges


def dataset_stats(dataset: str | Path, split: str | None = None, verify: bool = False,
                  out: str | Path | None = None, allow_incomplete: bool = False) -> dict:
    """Prints the statistics of each split (or one); also writes them to the JSON file `out` when given."""
    from cogad.dataset.shards import ShardReader, check_readable, write_json_atomic
    from cogad.dataset.stats import format_stats, split_stats

    manifest = check_readable(Path(dataset), (split,) if split else None, allow_incomplete)
    splits = [split] if split else list(manifest["splits"])
    report = {}
    for name in splits:
        reader = ShardReader(Path(dataset), name, verify=verify)
        report[name] = split_stats(reader)
        print(format_stats(name, report[name]))
        if verify:  # a damaged file raises on reading: reaching here means every checksum matched
            print(f"{name}: {reader.verified_files} files checked, every sha256 matches ({len(reader)} samples)")
    if out:
        write_json_atomic(out, report)
    return report


def show_sample(dataset: str | Path, split: str, index: int, out: str | Path, allow_incomplete: bool = False) -> Path:
    from cogad.dataset.shards import ShardReader, check_readable
    from cogad.figures.sample import render_sample_png

    check_readable(Path(dataset), (split,), allow_incomplete)
    reader = ShardReader(Path(dataset), split)
    if not 0 <= index < len(reader):
        raise UsageError(f"--index {index} out of range: split {split!r} has {len(reader)} samples (0..{len(reader) - 1})")
    path = render_sample_png(reader[index], reader.bev_spec, Path(out))
    print(f"wrote {path}")
    return path


def run_generate(args) -> int:
    generate_dataset(args.out, args.scenes, split_seed_ranges(args), args.density, args.episodes_per_shard,
                     args.workers, args.bev, args.balance_scenes, args.quiet, args.steering_noise,
                     args.stop_noise)
    return EXIT_OK


def run_stats(args) -> int:
    dataset_stats(_dataset_argument(args, "stats"), args.split, args.verify, args.out, args.allow_incomplete)
    return EXIT_OK


def _dataset_argument(args, command: str) -> str:
    if (args.dataset is None) == (args.data is None):
        raise UsageError(f"name the dataset once: `cogad data {command} --data DATASET`")
    return args.data or args.dataset


def run_show(args) -> int:
    show_sample(_dataset_argument(args, "show"), args.split, args.index, args.out, args.allow_incomplete)
    return EXIT_OK


def add_arguments(subparsers) -> None:
    data = add_command(subparsers, "data", "record, inspect and render driving data")
    sub = data.add_subparsers(dest="data_command", required=True)

    gen = add_command(sub, "generate", "record expert driving from highway-env into shards (parallel, resumable)")
    gen.add_argument("--out", type=output_folder, required=True, help="dataset folder (created; an existing one is resumed)")
    gen.add_argument("--scenes", type=scene_list, default=",".join(all_scenes()), help="comma-separated scene names")
    gen.add_argument("--train", type=non_negative_int, default=40, help="training episodes per scene (seeds 0..)")
    gen.add_argument("--val", type=non_negative_int, default=4, help="validation episodes per scene (seeds 1000000..)")
    gen.add_argument("--test", type=non_negative_int, default=4, help="test episodes per scene (seeds 2000000..)")
    for split in ("train", "val", "test"):
        gen.add_argument(f"--{split}-seeds", type=split_seed_range, default=None, metavar="FIRST-LAST",
                         help=f"explicit inclusive seed range of the {split} split (replaces --{split}); the "
                              f"splits' ranges must not overlap")
    gen.add_argument("--balance-scenes", action="store_true",
                     help="give scenes with shorter episodes proportionally more seeds, so that every scene "
                          "yields about as many samples as the longest")
    gen.add_argument("--density", type=float, default=1.0, help="traffic density multiplier in [0.05, 5]")
    gen.add_argument("--steering-noise", type=float, default=0.0, metavar="RAD",
                     help="recovery data: perturb the expert's steering by up to RAD in windows of about 0.8 s every "
                          "8 s, in the training split only; keyframes keep only unperturbed futures (0: none)")
    gen.add_argument("--stop-noise", type=float, default=0.0, metavar="SECONDS",
                     help="recovery data: record each training episode a second time with one forced stop of the "
                          "expert, due by SECONDS (taken once it is below 12 m/s), and add that run's keyframes from "
                          "the stop on, so that the data shows it pulling away from a standstill (0: none)")
    gen.add_argument("--episodes-per-shard", type=positive_int, default=4, help="episodes written into one shard")
    gen.add_argument("--workers", type=positive_int, default=2, help="worker processes")
    gen.add_argument("--bev", choices=sorted(BEV_PRESETS), default="highway",
                     help="raster geometry: 'highway' (-20..100 m ahead, +-24 m, 150 x 96, what the shipped "
                          "checkpoints read) or 'paper' (the paper's 60 x 30 m centred, 100 x 100)")
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    gen.set_defaults(func=run_generate)

    stats = add_command(sub, "stats", "counts per scene and command, speed and curvature distributions")
    stats.add_argument("dataset", nargs="?", default=None, help="dataset folder (or --data, as the other commands)")
    stats.add_argument("--data", default=None, help="dataset folder")
    stats.add_argument("--split", default=None, help="one split (default: every split)")
    stats.add_argument("--verify", action="store_true", help="also check every file's checksum")
    stats.add_argument("--out", type=output_file, default=None, help="also write the figures to this JSON file")
    stats.add_argument("--allow-incomplete", action="store_true", help=ALLOW_INCOMPLETE_HELP)
    stats.set_defaults(func=run_stats)

    show = add_command(sub, "show", "render one sample to a PNG")
    show.add_argument("dataset", nargs="?", default=None, help="dataset folder (or --data, as the other commands)")
    show.add_argument("--data", default=None, help="dataset folder")
    show.add_argument("--split", default="test", help="split to read (test, as everywhere else)")
    show.add_argument("--index", type=int, default=0, help="sample index in the split")
    show.add_argument("--out", type=output_file, default="sample.png", help="PNG file to write")
    show.add_argument("--allow-incomplete", action="store_true", help=ALLOW_INCOMPLETE_HELP)
    show.set_defaults(func=run_show)
