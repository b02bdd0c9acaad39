"""`cogad plan`: one dataset sample through the network and the safety layer, written as JSON."""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from cogad.cli.common import (ALLOW_INCOMPLETE_HELP, DEFAULT_CHECKPOINT, EXIT_OK, NO_OCCUPANCY_HELP, UsageError,
                              add_command, add_inference_mode_argument, add_network_arguments, non_negative_float,
                              output_file)

BOUNDARY_SOURCES = ("none", "ground-truth")


def plan_sample(data: str | Path, split: str = "test", index: int = 0, checkpoint: str | Path = DEFAULT_CHECKPOINT,
                inference_mode: str = "deterministic", seed: int = 0, boundaries: str = "none",
                out: str | Path = "plan.json", figure: str | Path | None = None, time_budget: float = 1.0,
                sensor_occupancy: bool = True, device: str = "auto", allow_incomplete: bool = False,
                log_mcap: str | Path | None = None) -> dict:
    """Plans sample `index` of `split`; writes the plan JSON (and the BEV figure, and the MCAP log of
    the tick); returns the JSON body. checkpoint: a checkpoint folder or an .onnx export."""
    from cogad.dataset.sample import EgoStateColumn
    from cogad.dataset.shards import ShardReader, check_readable, write_json_atomic
    from cogad.safety.types import EgoState, RoadBoundaries
    from cogad.sim.road_map import MapClass
    from cogad.stack.planner import NetworkPlanner, stack_safety_layer

    check_readable(Path(data), (split,), allow_incomplete)
    reader = ShardReader(Path(data), split)
    if not 0 <= index < len(reader):
        raise UsageError(f"--index {index} out of range: split {split!r} has {len(reader)} samples")
    sample = reader[index]
    planner = NetworkPlanner.from_checkpoint(checkpoint, device, inference_mode=inference_mode, seed=seed,
                                             safety=stack_safety_layer(time_budget),
                                             sensor_occupancy=sensor_occupancy, bev_spec=reader.bev_spec,
                                             tick_s=None)  # one plan, not a control loop: its own budget
    road = None
    if boundaries == "ground-truth":
        keep = sample.map_mask & (sample.map_classes == MapClass.BOUNDARY)
        road = RoadBoundaries(sample.map_points[keep].astype(float))
    speed, accel, yaw_rate = (float(sample.ego_state[c]) for c in EgoStateColumn)
    ego = EgoState.from_yaw_rate(speed, accel, yaw_rate)
    result = planner.plan(sample.raster, int(sample.command), ego, road, route_points=sample.route_points)
    h = result.handoff
    body = {"schema": "cogad.plan/1", "data": str(data), "split": split, "index": index,
            "scene": int(sample.scene), "seed": int(sample.seed), "time_s": float(sample.time_s),
            "command": int(sample.command), "ego_state": [float(v) for v in sample.ego_state],
            "raw": {"xy": result.raw.tolist(), "intent": result.intent, "mode": result.mode},
            "ground_truth": sample.ego_future[:, :2].tolist(), "handoff": json.loads(h.to_json()),
            "vehicle": asdict(planner.safety.vehicle)}
    print(f"status {h.status.value} {list(h.reasons)}; selected candidate {h.selected}; "
          f"{len(h.t)} points over {h.duration:.2f} s; network {result.network_s * 1e3:.1f} ms, "
          f"safety {h.timings_s.get('total', sum(v for k, v in h.timings_s.items() if k != 'network')) * 1e3:.1f} ms")
    print(f"wrote {write_json_atomic(out, body)}")
    if log_mcap:
        from cogad.stack.inputs import to_safety_inputs
        from cogad.stack.mcap_log import HandoffLog

        # a recorded sample has no map pose: the log is in the ego frame (base_link)
        with HandoffLog(log_mcap) as log:
            log.write(float(sample.time_s), h, raw=result.raw, predicted=to_safety_inputs(result.output)[1],
                      boundaries=road, vehicle_size=(planner.safety.vehicle.length, planner.safety.vehicle.width))
        print(f"wrote {log.path}")
    if figure:
        from cogad.figures.plan import plot_plan

        print(f"wrote {plot_plan(sample, reader.bev_spec, result.output, h, figure, f'{split} sample {index}')}")
    return body


def run(args) -> int:
    plan_sample(args.data, args.split, args.index, args.checkpoint, args.inference_mode, args.seed, args.boundaries,
                args.out, args.figure, args.time_budget, not args.no_sensor_occupancy, args.device, args.allow_incomplete,
                args.log_mcap)
    return EXIT_OK


def add_arguments(subparsers) -> None:
    pl = add_command(subparsers, "plan", "plan one dataset sample with the network and the safety layer; write JSON")
    pl.add_argument("--data", required=True, help="dataset folder")
    pl.add_argument("--split", default="test", help="split to read")
    pl.add_argument("--index", type=int, default=0, help="sample index in the split")
    add_network_arguments(pl)
    add_inference_mode_argument(pl)
    pl.add_argument("--seed", type=int, default=0, help="seed of the sampling modes")
    pl.add_argument("--boundaries", choices=BOUNDARY_SOURCES, default="none",
                    help="road boundaries for the safety layer's road check")
    pl.add_argument("--out", type=output_file, default="plan.json", help="JSON file to write")
    pl.add_argument("--figure", type=output_file, default=None, help="also draw the BEV plan figure to this PNG")
    pl.add_argument("--log-mcap", type=output_file, default=None, metavar="FILE",
                    help="also write the tick as ROS 2 messages into this MCAP file: the hand-off as "
                         "autoware_planning_msgs/Trajectory and a Foxglove SceneUpdate (ego frame)")
    pl.add_argument("--time-budget", type=non_negative_float, default=1.0,
                    help="safety layer budget [s]; offline the default is generous (a real-time 10 Hz loop leaves it "
                         "about 0.06, see `cogad bench stack`)")
    pl.add_argument("--no-sensor-occupancy", action="store_true", help=NO_OCCUPANCY_HELP)
    pl.add_argument("--allow-incomplete", action="store_true", help=ALLOW_INCOMPLETE_HELP)
    pl.set_defaults(func=run)
