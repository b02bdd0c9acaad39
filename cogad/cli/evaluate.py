"""`cogad eval`: open-loop figures on dataset samples, closed-loop driving in highway-env."""
from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

from cogad.cli.common import (ALLOW_INCOMPLETE_HELP, DEFAULT_CHECKPOINT, EXIT_OK, NO_OCCUPANCY_HELP, UsageError,
                              add_command, add_inference_mode_argument, add_network_arguments, all_scenes,
                              non_negative_float, non_negative_int, output_file, output_folder, positive_int,
                              scene_list, seed_range)


def eval_open_loop(data: str | Path, checkpoint: str | Path = DEFAULT_CHECKPOINT, split: str = "test",
                   inference_mode: str = "deterministic", batch_size: int = 32, max_samples: int = 0, seed: int = 0,
                   out: str | Path | None = None, refine: bool = True, time_budget: float = 1.0,
                   sensor_occupancy: bool = True, quiet: bool = False, device: str = "auto",
                   allow_incomplete: bool = False) -> dict:
    """The open-loop result (also written to `out` when given), its table printed. checkpoint: a
    checkpoint folder or an .onnx export."""
    from cogad.dataset.shards import check_readable, write_json_atomic
    from cogad.evaluation.open_loop.evaluator import evaluate, format_table
    from cogad.model.backends import load_network
    from cogad.stack.planner import stack_safety_layer

    model = load_network(checkpoint, device)
    check_readable(Path(data), (split,), allow_incomplete)
    # offline, the budget is generous so that machine load cannot turn refinements into fallbacks;
    # the latencies are reported beside the figures
    safety = stack_safety_layer(time_budget) if refine else None
    result = evaluate(model, data, split, inference_mode, batch_size, max_samples, seed, progress=not quiet, safety=safety,
                      sensor_occupancy=sensor_occupancy)
    result["checkpoint"] = str(checkpoint)
    if safety is not None:
        result["vehicle"] = asdict(safety.vehicle)
    print(format_table(result))
    if out:
        print(f"wrote {write_json_atomic(out, result)}")
    return result


def planner_list(text: str) -> tuple[str, ...]:
    from cogad.evaluation.closed_loop.planners import PLANNERS

    names = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [p for p in names if p not in PLANNERS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown planners {bad}; choose from {', '.join(PLANNERS)}")
    return names


def eval_closed_loop(seeds: tuple[int, ...], out: str | Path, scenes: tuple[str, ...] | None = None,
                     planners: tuple[str, ...] | None = None, checkpoint: str | Path = DEFAULT_CHECKPOINT,
                     inference_mode: str = "deterministic", truth_agents: bool = False, sensor_occupancy: bool = True,
                     workers: int = 2, record: int = 0, allow_training_seeds: bool = False, time_budget: float = 0.0,
                     quiet: bool = False, force: bool = False, device: str = "auto",
                     log_mcap: str | Path | None = None) -> dict:
    """Every planner on every (scene, seed); the summary (also in out/summary.json), its table printed."""
    from cogad.dataset.generate import SPLIT_SEED_BASE
    from cogad.evaluation.closed_loop.planners import PLANNERS
    from cogad.evaluation.closed_loop.runner import format_summary, run

    train_hi = SPLIT_SEED_BASE["val"]
    if any(SPLIT_SEED_BASE["train"] <= s < train_hi for s in seeds) and not allow_training_seeds:
        raise UsageError(f"seeds below {train_hi} are the data engine's training seeds; evaluate on seeds from "
                         f"{SPLIT_SEED_BASE['test']} (test) or pass --allow-training-seeds to override")
    summary = run(scenes or all_scenes(), seeds, planners or PLANNERS, checkpoint, out, workers, inference_mode,
                  truth_agents, record, progress=not quiet, time_budget_s=time_budget, sensor_occupancy=sensor_occupancy,
                  force=force, device=device, log_mcap=log_mcap)
    print(format_summary(summary))
    print(f"wrote {Path(out) / 'summary.json'} and one JSON per episode in {Path(out) / 'episodes'}")
    return summary


def run_open_loop(args) -> int:
    eval_open_loop(args.data, args.checkpoint, args.split, args.inference_mode, args.batch_size, args.max_samples,
                   args.seed, args.out, not args.no_refine, args.time_budget, not args.no_sensor_occupancy, args.quiet,
                   args.device, args.allow_incomplete)
    return EXIT_OK


def run_closed_loop(args) -> int:
    eval_closed_loop(args.seeds, args.out, args.scenes, args.planners, args.checkpoint, args.inference_mode,
                     args.truth_agents, not args.no_sensor_occupancy, args.workers, args.record,
                     args.allow_training_seeds, args.time_budget, args.quiet, args.force, args.device, args.log_mcap)
    return EXIT_OK


def add_arguments(subparsers) -> None:
    from cogad.evaluation.closed_loop.planners import PLANNERS

    ev = add_command(subparsers, "eval", "evaluation").add_subparsers(dest="eval_command", required=True)
    ol = add_command(ev, "open-loop", "L2 and collisions (ST-P3 and UniAD protocols), intent accuracy, perception AP")
    add_network_arguments(ol)
    ol.add_argument("--data", required=True, help="dataset folder")
    ol.add_argument("--split", default="test", help="split to evaluate")
    add_inference_mode_argument(ol)
    ol.add_argument("--batch-size", type=positive_int, default=32, help="network batch size")
    ol.add_argument("--max-samples", type=non_negative_int, default=0, help="cap on samples (0: all)")
    ol.add_argument("--seed", type=int, default=0, help="seed of the sampling modes")
    ol.add_argument("--out", type=output_file, default=None, help="JSON file for the figures")
    ol.add_argument("--no-refine", action="store_true", help="skip the safety layer (raw network and baseline only)")
    ol.add_argument("--time-budget", type=non_negative_float, default=1.0, help="safety layer budget per sample [s]")
    ol.add_argument("--no-sensor-occupancy", action="store_true", help=NO_OCCUPANCY_HELP)
    ol.add_argument("--allow-incomplete", action="store_true", help=ALLOW_INCOMPLETE_HELP)
    ol.add_argument("--quiet", action="store_true", help="no progress bar")
    ol.set_defaults(func=run_open_loop)

    cl = add_command(ev, "closed-loop", "drive highway-env with each planner at 10 Hz; per-episode JSON and a summary")
    cl.add_argument("--scenes", type=scene_list, default=",".join(all_scenes()), help="comma-separated scene names")
    cl.add_argument("--seeds", type=seed_range, default="2000000-2000001", help="e.g. 2000000-2000009 (test range)")
    cl.add_argument("--planners", type=planner_list, default=",".join(PLANNERS), help="comma-separated planner names")
    add_network_arguments(cl)
    add_inference_mode_argument(cl)
    cl.add_argument("--truth-agents", action="store_true", help="cogad-safe screens the simulator's agents (diagnosis)")
    cl.add_argument("--no-sensor-occupancy", action="store_true", help=NO_OCCUPANCY_HELP)
    cl.add_argument("--workers", type=positive_int, default=2, help="episode processes")
    cl.add_argument("--record", type=non_negative_int, default=0, help="GIFs of the first N (scene, seed) pairs per planner")
    cl.add_argument("--out", type=output_folder, default="out/closed_loop", help="output folder")
    cl.add_argument("--log-mcap", type=output_folder, default=None, metavar="FOLDER",
                    help="also write each episode's ticks as ROS 2 messages into FOLDER/<planner>_<scene>_<seed>.mcap: "
                         "the hand-off as autoware_planning_msgs/Trajectory and Foxglove SceneUpdates (map frame)")
    cl.add_argument("--allow-training-seeds", action="store_true", help="allow seeds of the training range")
    cl.add_argument("--time-budget", type=non_negative_float, default=0.0,
                    help="safety layer wall-clock budget per tick [s]; 0: none, so that episodes are "
                         "reproducible under any load (max 3 refinement attempts still bound the work; "
                         "`cogad bench stack` measures the latency under the real-time budget)")
    cl.add_argument("--force", action="store_true",
                    help="run every episode again, even one recorded in --out with the same settings (an episode "
                         "recorded with other settings, weights or code is always run again)")
    cl.add_argument("--quiet", action="store_true", help="no progress bar")
    cl.set_defaults(func=run_closed_loop)
