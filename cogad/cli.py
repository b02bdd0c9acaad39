"""The `cogad` command line.

Exit codes: 0 success; 1 unexpected internal error; 2 bad arguments; 3 bad input data or files.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_DATA = 0, 1, 2, 3
# the shipped checkpoint of the `small` preset (README: how it was trained)
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "small"


class UsageError(ValueError):
    """Arguments that cannot be used; the message says which and why."""


def _scenes(text: str) -> tuple[str, ...]:
    from cogad.data.scenes import scene_spec

    names = tuple(s.strip() for s in text.split(",") if s.strip())
    for name in names:
        scene_spec(name)
    return names


def _generator_config(args):
    from cogad.data.generate import GeneratorConfig
    from cogad.data.raster import BevSpec

    bev = BevSpec(x_range=(-args.range_x / 2, args.range_x / 2), y_range=(-args.range_y / 2, args.range_y / 2),
                  height=args.bev_size[0], width=args.bev_size[1])
    return GeneratorConfig(scenes=args.scenes, episodes={"train": args.train, "val": args.val, "test": args.test},
                           density=args.density, episodes_per_shard=args.episodes_per_shard, bev=bev)


def cmd_data_generate(args) -> int:
    from cogad.data.generate import describe, generate, rejected_total

    config = _generator_config(args)
    manifest = generate(Path(args.out), config, workers=args.workers, progress=not args.quiet)
    print(describe(manifest))
    rejected = rejected_total(manifest)
    print(f"episodes kept out (expert crashed or left the road): {sum(rejected.values())} {rejected or ''}".rstrip())
    print(f"manifest: {Path(args.out) / 'manifest.json'}")
    return EXIT_OK


def cmd_data_stats(args) -> int:
    from cogad.data.shards import ShardReader, load_manifest
    from cogad.data.stats import format_stats, split_stats

    manifest = load_manifest(Path(args.dataset))
    splits = [args.split] if args.split else list(manifest["splits"])
    report = {}
    for split in splits:
        reader = ShardReader(Path(args.dataset), split, verify=args.verify)
        report[split] = split_stats(reader)
        print(format_stats(split, report[split]))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return EXIT_OK


def cmd_data_show(args) -> int:
    from cogad.data.shards import ShardReader
    from cogad.data.show import render_sample_png

    reader = ShardReader(Path(args.dataset), args.split)
    if not len(reader):
        raise UsageError(f"split {args.split!r} of {args.dataset} holds no samples")
    if not 0 <= args.index < len(reader):
        raise UsageError(f"--index {args.index} out of range: split {args.split!r} has {len(reader)} samples (0..{len(reader) - 1})")
    path = render_sample_png(reader[args.index], reader.bev_spec, Path(args.out))
    print(f"wrote {path}")
    return EXIT_OK


def cmd_bench_data(args) -> int:
    from benchmarks.bench_data import run

    run(episodes=args.episodes, workers=args.workers, markdown=args.markdown)
    return EXIT_OK


def cmd_eval_open_loop(args) -> int:
    from cogad.checkpoint import load_model
    from cogad.data.shards import write_json_atomic
    from cogad.evaluation.open_loop import evaluate, format_table

    from safety.pipeline import SafetyLayer

    model, _ = load_model(args.checkpoint)
    from safety.config import SafetyConfig

    # offline, the budget is generous so that machine load cannot turn refinements into fallbacks;
    # the latencies are reported beside the figures
    safety = None if args.no_refine else SafetyLayer(config=SafetyConfig(time_budget_s=args.time_budget))
    result = evaluate(model, args.data, args.split, args.mode, args.batch_size, args.max_samples, args.seed,
                      progress=not args.quiet, safety=safety, sensor_occupancy=not args.no_sensor_occupancy)
    result["checkpoint"] = str(args.checkpoint)
    print(format_table(result))
    if args.out:
        print(f"wrote {write_json_atomic(args.out, result)}")
    return EXIT_OK


def cmd_plan(args) -> int:
    from cogad.data.road_map import MapClass
    from cogad.data.shards import ShardReader
    from cogad.data.shards import write_json_atomic
    from cogad.stack import NetworkPlanner
    from safety.types import EgoState, RoadBoundaries

    reader = ShardReader(Path(args.data), args.split)
    if not 0 <= args.index < len(reader):
        raise UsageError(f"--index {args.index} out of range: split {args.split!r} has {len(reader)} samples")
    sample = reader[args.index]
    from safety.config import SafetyConfig
    from safety.pipeline import SafetyLayer

    planner = NetworkPlanner.from_checkpoint(args.checkpoint, inference_mode=args.mode, seed=args.seed,
                                             safety=SafetyLayer(config=SafetyConfig(time_budget_s=args.time_budget)),
                                             sensor_occupancy=not args.no_sensor_occupancy, bev_spec=reader.bev_spec)
    boundaries = None
    if args.boundaries == "ground-truth":
        keep = sample.map_mask & (sample.map_classes == MapClass.BOUNDARY)
        boundaries = RoadBoundaries(sample.map_points[keep].astype(float))
    speed, accel, yaw_rate = (float(v) for v in sample.ego_state)
    ego = EgoState.from_yaw_rate(speed, accel, yaw_rate)
    result = planner.plan(sample.raster, int(sample.command), ego, boundaries)
    h = result.handoff
    body = {"schema": "cogad.plan/1", "data": str(args.data), "split": args.split, "index": args.index,
            "scene": int(sample.scene), "seed": int(sample.seed), "time_s": float(sample.time_s),
            "command": int(sample.command), "ego_state": [float(v) for v in sample.ego_state], "raw": {"xy": result.raw.tolist(), "intent": result.intent, "mode": result.mode},
            "ground_truth": sample.ego_future[:, :2].tolist(), "handoff": json.loads(h.to_json())}
    print(f"status {h.status.value} {list(h.reasons)}; selected candidate {h.selected}; "
          f"{len(h.t)} points over {h.duration:.2f} s; network {result.network_s * 1e3:.1f} ms, "
          f"safety {h.timings_s.get('total', sum(v for k, v in h.timings_s.items() if k != 'network')) * 1e3:.1f} ms")
    print(f"wrote {write_json_atomic(args.out, body)}")
    if args.figure:
        from cogad.visualise import plot_plan

        print(f"wrote {plot_plan(sample, reader.bev_spec, result.output, h, args.figure, f'{args.split} sample {args.index}')}")
    return EXIT_OK


def _seed_range(text: str) -> tuple[int, ...]:
    """'2000000-2000004' or '2000000,2000007' -> seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            lo, hi = (int(v) for v in part.split("-", 1))
            if hi < lo:
                raise argparse.ArgumentTypeError(f"empty seed range {part!r}")
            seeds += range(lo, hi + 1)
        elif part:
            seeds.append(int(part))
    if not seeds:
        raise argparse.ArgumentTypeError("no seeds given")
    return tuple(seeds)


def cmd_eval_closed_loop(args) -> int:
    from cogad.closed_loop.runner import format_summary, run
    from cogad.data.generate import SPLIT_SEED_BASE

    train_hi = SPLIT_SEED_BASE["val"]
    if any(SPLIT_SEED_BASE["train"] <= s < train_hi for s in args.seeds) and not args.allow_training_seeds:
        raise UsageError(f"seeds below {train_hi} are the data engine's training seeds; evaluate on seeds from "
                         f"{SPLIT_SEED_BASE['test']} (test) or pass --allow-training-seeds to override")
    summary = run(args.scenes, args.seeds, args.planners, args.checkpoint, args.out, args.workers, args.mode,
                  args.truth_agents, args.record, progress=not args.quiet, time_budget_s=args.time_budget,
                  sensor_occupancy=not args.no_sensor_occupancy)
    print(format_summary(summary))
    print(f"wrote {Path(args.out) / 'summary.json'} and one JSON per episode in {Path(args.out) / 'episodes'}")
    return EXIT_OK


def _planner_list(text: str) -> tuple[str, ...]:
    from cogad.closed_loop.planners import PLANNERS

    names = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [p for p in names if p not in PLANNERS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown planners {bad}; choose from {', '.join(PLANNERS)}")
    return names


def cmd_report(args) -> int:
    from cogad.report import write_report

    if not (args.open_loop or args.closed_loop or args.plan):
        raise UsageError("give at least one of --open-loop, --closed-loop, --plan")
    for path in [args.open_loop, args.closed_loop, *args.plan]:
        if path and not Path(path).exists():
            raise UsageError(f"{path} does not exist; write it with cogad eval open-loop/closed-loop or cogad plan")
    print(f"wrote {write_report(args.out, args.open_loop, args.closed_loop, tuple(args.plan))}")
    return EXIT_OK


def cmd_bench_safety(args) -> int:
    from benchmarks.bench_safety import run

    run(repeats=args.repeats, memory_cycles=args.memory_cycles, naive=not args.no_naive, markdown=args.markdown)
    return EXIT_OK


def cmd_bench_stack(args) -> int:
    from benchmarks.bench_stack import run

    run(args.checkpoint, args.scenes, args.seed, args.max_ticks, args.time_budget, markdown=args.markdown)
    return EXIT_OK


def cmd_bench_model(args) -> int:
    from benchmarks.bench_model import run

    run(repeats=args.repeats, markdown=args.markdown)
    return EXIT_OK


def cmd_demo(args) -> int:
    """The main job on the embedded default: a fresh highway-env test set (seeds no training run saw),
    its statistics, the shipped checkpoint's open-loop figures (raw and refined) beside the
    constant-velocity baseline, one sample planned end to end and drawn, one closed-loop episode per
    scene with every planner, and the Markdown report."""
    out = Path(args.out)
    gen = argparse.Namespace(out=str(out / "dataset"), scenes=tuple(_scenes("highway,merge,roundabout,intersection,exit")),
                             train=0, val=0, test=args.episodes, density=1.0, episodes_per_shard=1, workers=args.workers,
                             range_x=60.0, range_y=30.0, bev_size=(100, 100), quiet=False)
    cmd_data_generate(gen)
    cmd_data_stats(argparse.Namespace(dataset=gen.out, split=None, verify=True, json=str(out / "stats.json")))
    cmd_data_show(argparse.Namespace(dataset=gen.out, split="test", index=args.index, out=str(out / "sample.png")))
    cmd_eval_open_loop(argparse.Namespace(checkpoint=args.checkpoint, data=gen.out, split="test", mode="deterministic",
                                          batch_size=32, max_samples=0, seed=0, out=str(out / "open_loop.json"), quiet=True,
                                          no_refine=False, time_budget=1.0, no_sensor_occupancy=False))
    cmd_plan(argparse.Namespace(data=gen.out, split="test", index=args.index, checkpoint=args.checkpoint,
                                mode="deterministic", seed=0, boundaries="ground-truth", out=str(out / "plan.json"),
                                figure=str(out / "plan.png"), time_budget=1.0, no_sensor_occupancy=False))
    cmd_eval_closed_loop(argparse.Namespace(
        scenes=("highway", "merge", "roundabout", "intersection", "exit"), seeds=(2_000_000,),
        planners=("expert", "constant-velocity", "cogad-raw", "cogad-safe"), checkpoint=args.checkpoint, out=str(out / "closed_loop"),
        workers=args.workers, mode="deterministic", truth_agents=False, record=1, quiet=False, allow_training_seeds=False,
        time_budget=0.0, no_sensor_occupancy=False))
    cmd_report(argparse.Namespace(open_loop=str(out / "open_loop.json"), closed_loop=str(out / "closed_loop" / "summary.json"),
                                  plan=[str(out / "plan.json")], out=str(out / "report")))
    print(f"demo outputs in {out}: dataset/, stats.json, sample.png, open_loop.json, plan.json, plan.png, "
          f"closed_loop/ (episode JSON, GIFs, summary.json), report/report.md")
    return EXIT_OK


NO_OCCUPANCY_HELP = "screen only the network's predicted agents, not also the raster's own occupancy (ablation)"
ABLATIONS = ("bev_interaction", "instance_interaction", "intent_uncertainty", "trajectory_uncertainty", "bev_adapter",
             "mode_sharing", "bidirectional")


def _model_config(args):
    from cogad.config import ModelConfig, preset

    if args.model_config:
        config = ModelConfig.load(args.model_config)
    else:
        config = preset(args.preset)
    overrides = {name: False for name in ABLATIONS if getattr(args, f"no_{name}")}
    if args.ego_speed:
        overrides["ego_speed_input"] = True
    return ModelConfig.from_json({**config.to_json(), **overrides})


def cmd_train(args) -> int:
    from cogad.training import TrainConfig, train

    config = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                         num_workers=args.loader_workers, max_samples_per_epoch=args.max_samples_per_epoch,
                         max_val_samples=args.max_val_samples, threads=args.threads,
                         save_every_steps=args.save_every)
    metrics = train(Path(args.data), Path(args.out), _model_config(args), config, resume=not args.restart,
                    device=args.device, progress=not args.quiet)
    if metrics:
        print(json.dumps(metrics, indent=1))
    print(f"checkpoint: {Path(args.out) / 'final'} (resumable state in {Path(args.out) / 'last'})")
    return EXIT_OK


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _non_negative_float(text: str) -> float:
    value = float(text)
    if not value >= 0:  # also refuses nan
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value


def _scene_list(text: str) -> tuple[str, ...]:
    from cogad.data.scenes import UnknownSceneError

    try:
        return _scenes(text)
    except UnknownSceneError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cogad", description="CogAD planning stack")
    sub = parser.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="record, inspect and render driving data").add_subparsers(dest="data_command", required=True)
    gen = data.add_parser("generate", help="record expert driving from highway-env into shards (parallel, resumable)")
    gen.add_argument("--out", required=True, help="dataset folder (created; an existing one is resumed)")
    gen.add_argument("--scenes", type=_scene_list, default=("highway", "merge", "roundabout", "intersection", "exit"),
                     help="comma-separated scene names (default: all five)")
    gen.add_argument("--train", type=_non_negative_int, default=40, help="training episodes per scene (seeds 0..)")
    gen.add_argument("--val", type=_non_negative_int, default=4, help="validation episodes per scene (seeds 1000000..)")
    gen.add_argument("--test", type=_non_negative_int, default=4, help="test episodes per scene (seeds 2000000..)")
    gen.add_argument("--density", type=float, default=1.0, help="traffic density multiplier in [0.05, 5]")
    gen.add_argument("--episodes-per-shard", type=_positive_int, default=4)
    gen.add_argument("--workers", type=_positive_int, default=2, help="worker processes")
    gen.add_argument("--range-x", type=float, default=60.0, help="BEV longitudinal extent [m], centred on the ego")
    gen.add_argument("--range-y", type=float, default=30.0, help="BEV lateral extent [m], centred on the ego")
    gen.add_argument("--bev-size", type=_positive_int, nargs=2, default=(100, 100), metavar=("H", "W"))
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    gen.set_defaults(func=cmd_data_generate)

    stats = data.add_parser("stats", help="counts per scene and command, speed and curvature distributions")
    stats.add_argument("dataset")
    stats.add_argument("--split", default=None)
    stats.add_argument("--verify", action="store_true", help="also check every file's checksum")
    stats.add_argument("--json", default=None, help="also write the figures to this JSON file")
    stats.set_defaults(func=cmd_data_stats)

    show = data.add_parser("show", help="render one sample to a PNG")
    show.add_argument("dataset")
    show.add_argument("--split", default="train")
    show.add_argument("--index", type=int, default=0)
    show.add_argument("--out", default="sample.png")
    show.set_defaults(func=cmd_data_show)

    bench = sub.add_parser("bench", help="benchmarks").add_subparsers(dest="bench_command", required=True)
    bdata = bench.add_parser("data", help="data generation speed per worker")
    bdata.add_argument("--episodes", type=_positive_int, default=3, help="episodes per scene measured")
    bdata.add_argument("--workers", type=_positive_int, default=2, help="workers assumed for the 20k-sample estimate")
    bdata.add_argument("--markdown", default=None, help="also write the table to this Markdown file")
    bdata.set_defaults(func=cmd_bench_data)
    bsafe = bench.add_parser("safety", help="safety layer: screening vs a plain FCL loop, pipeline, OSQP, MPC, memory")
    bsafe.add_argument("--repeats", type=_positive_int, default=200)
    bsafe.add_argument("--memory-cycles", type=_positive_int, default=10_000)
    bsafe.add_argument("--no-naive", action="store_true", help="skip the plain FCL loop reference (about 20 s)")
    bsafe.add_argument("--markdown", default=None)
    bsafe.set_defaults(func=cmd_bench_safety)
    bmodel = bench.add_parser("model", help="network forward latency, parameters and training throughput")
    bmodel.add_argument("--repeats", type=_positive_int, default=100)
    bmodel.add_argument("--markdown", default=None)
    bmodel.set_defaults(func=cmd_bench_model)
    bstack = bench.add_parser("stack", help="closed-loop tick latency: network, each safety stage, controller (median, p99)")
    bstack.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    bstack.add_argument("--scenes", type=_scene_list, default=("highway", "merge", "intersection"))
    bstack.add_argument("--seed", type=int, default=2_000_000, help="a test seed (>= 2000000)")
    bstack.add_argument("--max-ticks", type=_positive_int, default=150, help="ticks per scene at most")
    bstack.add_argument("--time-budget", type=_non_negative_float, default=0.07,
                        help="safety layer budget per tick [s] (default 0.07: the 100 ms tick less the network's ~20 ms "
                             "p99 and a margin)")
    bstack.add_argument("--markdown", default=None)
    bstack.set_defaults(func=cmd_bench_stack)

    tr = sub.add_parser("train", help="train the CogAD network (resumable; DDP under torchrun)")
    tr.add_argument("--data", required=True, help="dataset folder from `cogad data generate`")
    tr.add_argument("--out", required=True, help="run folder: last/ (resumable), final/, tensorboard/")
    tr.add_argument("--preset", choices=("small", "paper"), default="small")
    tr.add_argument("--model-config", default=None, help="JSON file of ModelConfig fields (instead of --preset)")
    for name in ABLATIONS:
        tr.add_argument(f"--no-{name.replace('_', '-')}", action="store_true", help=f"ablation: switch off {name.replace('_', ' ')}")
    tr.add_argument("--ego-speed", action="store_true", help="feed the ego speed to the ego query (not the paper's setting)")
    tr.add_argument("--epochs", type=_positive_int, default=8)
    tr.add_argument("--batch-size", type=_positive_int, default=32, help="per process")
    tr.add_argument("--lr", type=float, default=4e-4)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--loader-workers", type=_non_negative_int, default=1)
    tr.add_argument("--threads", type=_non_negative_int, default=0, help="torch threads (0: torch's default)")
    tr.add_argument("--max-samples-per-epoch", type=_non_negative_int, default=0, help="cap per epoch (0: all)")
    tr.add_argument("--max-val-samples", type=_non_negative_int, default=0, help="cap on validation samples (0: all)")
    tr.add_argument("--save-every", type=_positive_int, default=200, help="steps between resumable checkpoints")
    tr.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N")
    tr.add_argument("--restart", action="store_true", help="ignore out/last and start afresh")
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("eval", help="evaluation").add_subparsers(dest="eval_command", required=True)
    ol = ev.add_parser("open-loop", help="L2 and collisions (ST-P3 and UniAD protocols), intent accuracy, perception AP")
    ol.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="checkpoint folder (default: the shipped one)")
    ol.add_argument("--data", required=True, help="dataset folder")
    ol.add_argument("--split", default="test")
    ol.add_argument("--mode", default="deterministic",
                    choices=("deterministic", "intent-sampling", "trajectory-sampling", "dual-sampling"))
    ol.add_argument("--batch-size", type=_positive_int, default=32)
    ol.add_argument("--max-samples", type=_non_negative_int, default=0)
    ol.add_argument("--seed", type=int, default=0, help="seed of the sampling modes")
    ol.add_argument("--out", default=None, help="JSON file for the figures")
    ol.add_argument("--no-refine", action="store_true", help="skip the safety layer (raw network and baseline only)")
    ol.add_argument("--time-budget", type=_non_negative_float, default=1.0, help="safety layer budget per sample [s] (default 1.0)")
    ol.add_argument("--no-sensor-occupancy", action="store_true",
                    help=NO_OCCUPANCY_HELP)
    ol.add_argument("--quiet", action="store_true")
    ol.set_defaults(func=cmd_eval_open_loop)

    pl = sub.add_parser("plan", help="plan one dataset sample with the network and the safety layer; write JSON")
    pl.add_argument("--data", required=True)
    pl.add_argument("--split", default="test")
    pl.add_argument("--index", type=int, default=0)
    pl.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    pl.add_argument("--mode", default="deterministic",
                    choices=("deterministic", "intent-sampling", "trajectory-sampling", "dual-sampling"))
    pl.add_argument("--seed", type=int, default=0)
    pl.add_argument("--boundaries", choices=("none", "ground-truth"), default="none",
                    help="road boundaries for the safety layer's road check")
    pl.add_argument("--out", default="plan.json")
    pl.add_argument("--figure", default=None, help="also draw the BEV plan figure to this PNG")
    pl.add_argument("--time-budget", type=_non_negative_float, default=1.0,
                    help="safety layer budget [s]; offline the default is generous (a real-time 10 Hz loop leaves it "
                         "about 0.07, see `cogad bench stack`)")
    pl.add_argument("--no-sensor-occupancy", action="store_true",
                    help=NO_OCCUPANCY_HELP)
    pl.set_defaults(func=cmd_plan)

    cl = ev.add_parser("closed-loop", help="drive highway-env with each planner at 10 Hz; per-episode JSON and a summary")
    cl.add_argument("--scenes", type=_scene_list, default=("highway", "merge", "roundabout", "intersection", "exit"))
    cl.add_argument("--seeds", type=_seed_range, default=(2_000_000, 2_000_001), help="e.g. 2000000-2000009 (test range)")
    cl.add_argument("--planners", type=_planner_list, default=("expert", "constant-velocity", "cogad-raw", "cogad-safe"))
    cl.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    cl.add_argument("--mode", default="deterministic",
                    choices=("deterministic", "intent-sampling", "trajectory-sampling", "dual-sampling"))
    cl.add_argument("--truth-agents", action="store_true", help="cogad-safe screens the simulator's agents (diagnosis)")
    cl.add_argument("--no-sensor-occupancy", action="store_true",
                    help=NO_OCCUPANCY_HELP)
    cl.add_argument("--workers", type=_positive_int, default=2)
    cl.add_argument("--record", type=_non_negative_int, default=0, help="GIFs of the first N (scene, seed) pairs per planner")
    cl.add_argument("--out", default="out/closed_loop")
    cl.add_argument("--allow-training-seeds", action="store_true")
    cl.add_argument("--time-budget", type=_non_negative_float, default=0.0,
                    help="safety layer wall-clock budget per tick [s]; 0 (default): none, so that episodes are "
                         "reproducible under any load (max 3 refinement attempts still bound the work; "
                         "`cogad bench stack` measures the latency under the real-time budget)")
    cl.add_argument("--quiet", action="store_true")
    cl.set_defaults(func=cmd_eval_closed_loop)

    rp = sub.add_parser("report", help="evaluation JSON to a Markdown report with figures")
    rp.add_argument("--open-loop", default=None, help="JSON from cogad eval open-loop --out")
    rp.add_argument("--closed-loop", default=None, help="summary.json from cogad eval closed-loop")
    rp.add_argument("--plan", action="append", default=[], help="JSON from cogad plan (its --figure PNG beside it)")
    rp.add_argument("--out", default="out/report")
    rp.set_defaults(func=cmd_report)

    demo = sub.add_parser("demo", help="the main job: fresh test data, open-loop figures of the shipped checkpoint, "
                                       "one sample planned through the safety layer")
    demo.add_argument("--out", default="out/demo")
    demo.add_argument("--episodes", type=_positive_int, default=1, help="test episodes per scene")
    demo.add_argument("--index", type=int, default=10, help="test sample to render and plan")
    demo.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    demo.add_argument("--workers", type=_positive_int, default=2)
    demo.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    from cogad.checkpoint import CheckpointError
    from cogad.data.scenes import UnknownSceneError
    from cogad.data.shards import DatasetError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except CheckpointError as exc:
        print(f"cogad: checkpoint error: {exc}", file=sys.stderr)
        return EXIT_DATA
    except (UsageError, UnknownSceneError, ValueError) as exc:
        print(f"cogad: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except DatasetError as exc:
        print(f"cogad: data error: {exc}", file=sys.stderr)
        return EXIT_DATA
    except KeyboardInterrupt:
        print("cogad: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
