"""`cogad bench`: speed, memory and forecast measurements (cogad.benchmarks), each beside its reference."""
from __future__ import annotations

from cogad.cli.common import (DEVICE_HELP, EXIT_OK, UsageError, add_command, add_network_arguments, non_negative_float,
                              output_file, positive_int, scene_list, seed_range)
from cogad.safety.config import REAL_TIME_BUDGET_S


def run_data(args) -> int:
    from cogad.benchmarks.bench_data import run

    run(episodes=args.episodes, workers=args.workers, markdown=args.out)
    return EXIT_OK


def run_safety(args) -> int:
    from cogad.benchmarks.bench_safety import run

    run(repeats=args.repeats, memory_cycles=args.memory_cycles, naive=not args.no_naive, markdown=args.out)
    return EXIT_OK


def run_model(args) -> int:
    from cogad.benchmarks.bench_model import run

    run(repeats=args.repeats, markdown=args.out, device=args.device)
    return EXIT_OK


def run_stack(args) -> int:
    from cogad.benchmarks.bench_stack import run
    from cogad.dataset.generate import SPLIT_SEED_BASE

    if args.seed < SPLIT_SEED_BASE["test"]:
        raise UsageError(f"--seed {args.seed} is not a test seed: benchmark on seeds from {SPLIT_SEED_BASE['test']}, "
                         "which no checkpoint was trained or validated on")

    run(args.checkpoint, args.scenes, args.seed, args.max_ticks, args.time_budget, markdown=args.out, device=args.device)
    return EXIT_OK


def run_occupancy(args) -> int:
    from cogad.benchmarks.bench_occupancy import run
    from cogad.dataset.generate import SPLIT_SEED_BASE

    if min(args.seeds) < SPLIT_SEED_BASE["test"]:
        raise UsageError(f"--seeds holds {min(args.seeds)}, not a test seed: benchmark on seeds from "
                         f"{SPLIT_SEED_BASE['test']}, which no checkpoint was trained or validated on")
    run(args.scenes, tuple(args.seeds), args.stride, args.max_ticks, markdown=args.out)
    return EXIT_OK


def add_arguments(subparsers) -> None:
    bench = add_command(subparsers, "bench", "benchmarks").add_subparsers(dest="bench_command", required=True)
    markdown = "also write the table to this Markdown file"

    def add_out(parser):
        parser.add_argument("--out", type=output_file, default=None, help=markdown)
    bdata = add_command(bench, "data", "data generation speed per worker")
    bdata.add_argument("--episodes", type=positive_int, default=3, help="episodes per scene measured")
    bdata.add_argument("--workers", type=positive_int, default=2, help="workers assumed for the 20k-sample estimate")
    add_out(bdata)
    bdata.set_defaults(func=run_data)

    bsafe = add_command(bench, "safety", "safety layer: screening vs a plain FCL loop, pipeline, OSQP, MPC, memory")
    bsafe.add_argument("--repeats", type=positive_int, default=200, help="timed repetitions of each measurement")
    bsafe.add_argument("--memory-cycles", type=positive_int, default=10_000, help="pipeline calls of the memory check")
    bsafe.add_argument("--no-naive", action="store_true", help="skip the plain FCL loop reference (about 2 min: every pair at 0.02 s)")
    add_out(bsafe)
    bsafe.set_defaults(func=run_safety)

    bmodel = add_command(bench, "model", "network forward latency (torch and onnxruntime), parameters and training "
                                         "throughput")
    bmodel.add_argument("--repeats", type=positive_int, default=100, help="timed forward passes")
    bmodel.add_argument("--device", default="auto", help=DEVICE_HELP)
    add_out(bmodel)
    bmodel.set_defaults(func=run_model)

    bstack = add_command(bench, "stack", "closed-loop tick latency: network, each safety stage, controller (median, p99)")
    add_network_arguments(bstack)
    bstack.add_argument("--scenes", type=scene_list, default="highway,merge,intersection",
                        help="comma-separated scene names")
    bstack.add_argument("--seed", type=int, default=2_000_000, help="a test seed (>= 2000000)")
    bstack.add_argument("--max-ticks", type=positive_int, default=150, help="ticks per scene at most")
    bstack.add_argument("--time-budget", type=non_negative_float, default=REAL_TIME_BUDGET_S,
                        help="safety layer budget per tick [s]: the 100 ms tick less the network's p99, the input "
                             "conversion and a margin for the refinement attempt under way")
    add_out(bstack)
    bstack.set_defaults(func=run_stack)

    bocc = add_command(bench, "occupancy", "the sensor's agents against where the simulator's cars went: velocity "
                                           "error, minADE/minFDE, miss rate, straight against along the lanes")
    bocc.add_argument("--scenes", type=scene_list, default="highway,merge,roundabout,intersection,exit",
                      help="comma-separated scene names")
    bocc.add_argument("--seeds", type=seed_range, default="2000000-2000001", help="test seeds (>= 2000000), e.g. 2000000-2000004")
    bocc.add_argument("--stride", type=positive_int, default=5, help="forecast every this many ticks")
    bocc.add_argument("--max-ticks", type=positive_int, default=100, help="ticks per episode forecast from, at most")
    add_out(bocc)
    bocc.set_defaults(func=run_occupancy)
