"""`cogad data`: record expert driving into shards, summarise them, render one sample."""
from __future__ import annotations

import json
from pathlib import Path

from cogad.cli.common import EXIT_OK, UsageError, add_command, all_scenes, non_negative_int, positive_int, scene_list


def generate_dataset(out: str | Path, scenes: tuple[str, ...], train: int, val: int, test: int, density: float = 1.0,
                     episodes_per_shard: int = 4, workers: int = 2, range_x: float = 60.0, range_y: float = 30.0,
                     bev_size: tuple[int, int] = (100, 100), quiet: bool = False) -> Path:
    """Records the episodes (resuming a partly written dataset) and prints what was kept; returns the folder."""
    from cogad.dataset.generate import GeneratorConfig, describe, generate, rejected_total
    from cogad.sim.raster import BevSpec

    bev = BevSpec(x_range=(-range_x / 2, range_x / 2), y_range=(-range_y / 2, range_y / 2),
                  height=bev_size[0], width=bev_size[1])
    config = GeneratorConfig(scenes=scenes, episodes={"train": train, "val": val, "test": test}, density=density,
                             episodes_per_shard=episodes_per_shard, bev=bev)
    manifest = generate(Path(out), config, workers=workers, progress=not quiet)
    print(describe(manifest))
    rejected = rejected_total(manifest)
    print(f"episodes kept out (expert crashed or left the road): {sum(rejected.values())} {rejected or ''}".rstrip())
    print(f"manifest: {Path(out) / 'manifest.json'}")
    return Path(out)


def dataset_stats(dataset: str | Path, split: str | None = None, verify: bool = False,
                  json_out: str | Path | None = None) -> dict:
    """Prints the statistics of each split (or one); also writes them to json_out when given."""
    from cogad.dataset.shards import ShardReader, load_manifest
    from cogad.dataset.stats import format_stats, split_stats

    manifest = load_manifest(Path(dataset))
    splits = [split] if split else list(manifest["splits"])
    report = {}
    for name in splits:
        reader = ShardReader(Path(dataset), name, verify=verify)
        report[name] = split_stats(reader)
        print(format_stats(name, report[name]))
    if json_out:
        Path(json_out).write_text(json.dumps(report, indent=2) + "\n")
    return report


def show_sample(dataset: str | Path, split: str, index: int, out: str | Path) -> Path:
    from cogad.dataset.shards import ShardReader
    from cogad.figures.sample import render_sample_png

    reader = ShardReader(Path(dataset), split)
    if not len(reader):
        raise UsageError(f"split {split!r} of {dataset} holds no samples")
    if not 0 <= index < len(reader):
        raise UsageError(f"--index {index} out of range: split {split!r} has {len(reader)} samples (0..{len(reader) - 1})")
    path = render_sample_png(reader[index], reader.bev_spec, Path(out))
    print(f"wrote {path}")
    return path


def run_generate(args) -> int:
    generate_dataset(args.out, args.scenes, args.train, args.val, args.test, args.density, args.episodes_per_shard,
                     args.workers, args.range_x, args.range_y, tuple(args.bev_size), args.quiet)
    return EXIT_OK


def run_stats(args) -> int:
    dataset_stats(args.dataset, args.split, args.verify, args.json)
    return EXIT_OK


def run_show(args) -> int:
    show_sample(args.dataset, args.split, args.index, args.out)
    return EXIT_OK


def add_arguments(subparsers) -> None:
    data = add_command(subparsers, "data", "record, inspect and render driving data")
    sub = data.add_subparsers(dest="data_command", required=True)

    gen = add_command(sub, "generate", "record expert driving from highway-env into shards (parallel, resumable)")
    gen.add_argument("--out", required=True, help="dataset folder (created; an existing one is resumed)")
    gen.add_argument("--scenes", type=scene_list, default=",".join(all_scenes()), help="comma-separated scene names")
    gen.add_argument("--train", type=non_negative_int, default=40, help="training episodes per scene (seeds 0..)")
    gen.add_argument("--val", type=non_negative_int, default=4, help="validation episodes per scene (seeds 1000000..)")
    gen.add_argument("--test", type=non_negative_int, default=4, help="test episodes per scene (seeds 2000000..)")
    gen.add_argument("--density", type=float, default=1.0, help="traffic density multiplier in [0.05, 5]")
    gen.add_argument("--episodes-per-shard", type=positive_int, default=4, help="episodes written into one shard")
    gen.add_argument("--workers", type=positive_int, default=2, help="worker processes")
    gen.add_argument("--range-x", type=float, default=60.0, help="BEV longitudinal extent [m], centred on the ego")
    gen.add_argument("--range-y", type=float, default=30.0, help="BEV lateral extent [m], centred on the ego")
    gen.add_argument("--bev-size", type=positive_int, nargs=2, default=(100, 100), metavar=("H", "W"),
                     help="BEV raster size in pixels")
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    gen.set_defaults(func=run_generate)

    stats = add_command(sub, "stats", "counts per scene and command, speed and curvature distributions")
    stats.add_argument("dataset", help="dataset folder")
    stats.add_argument("--split", default=None, help="one split (default: every split)")
    stats.add_argument("--verify", action="store_true", help="also check every file's checksum")
    stats.add_argument("--json", default=None, help="also write the figures to this JSON file")
    stats.set_defaults(func=run_stats)

    show = add_command(sub, "show", "render one sample to a PNG")
    show.add_argument("dataset", help="dataset folder")
    show.add_argument("--split", default="train", help="split to read")
    show.add_argument("--index", type=int, default=0, help="sample index in the split")
    show.add_argument("--out", default="sample.png", help="PNG file to write")
    show.set_defaults(func=run_show)
