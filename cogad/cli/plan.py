"""`cogad plan`: one dataset sample through the network and the safety layer, written as JSON."""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from cogad.cli.common import (DEFAULT_CHECKPOINT, EXIT_OK, NO_OCCUPANCY_HELP, UsageError, add_command,
                              inference_modes, non_negative_float)

BOUNDARY_SOURCES = ("none", "ground-truth")


def plan_sample(data: str | Path, split: str = "test", index: int = 0, checkpoint: str | Path = DEFAULT_CHECKPOINT,
                mode: str = "deterministic", seed: int = 0, boundaries: str = "none", out: str | Path = "plan.json",
                figure: str | Path | None = None, time_budget: float = 1.0, sensor_occupancy: bool = True) -> dict:
    """Plans sample `index` of `split`; writes the plan JSON (and the BEV figure); returns the JSON body."""
    from cogad.dataset.sample import EgoStateColumn
    from cogad.dataset.shards import ShardReader, write_json_atomic
    from cogad.safety.types import EgoState, RoadBoundaries
    from cogad.sim.road_map import MapClass
    from cogad.stack.planner import NetworkPlanner, stack_safety_layer

    reader = ShardReader(Path(data), split)
    if not 0 <= index < len(reader):
        raise UsageError(f"--index {index} out of range: split {split!r} has {len(reader)} samples")
    sample = reader[index]
    planner = NetworkPlanner.from_checkpoint(checkpoint, inference_mode=mode, seed=seed,
                                             safety=stack_safety_layer(time_budget),
                                             sensor_occupancy=sensor_occupancy, bev_spec=reader.bev_spec)
    road = None
    if boundaries == "ground-truth":
        keep = sample.map_mask & (sample.map_classes == MapClass.BOUNDARY)
        road = RoadBoundaries(sample.map_points[keep].astype(float))
    speed, accel, yaw_rate = (float(sample.ego_state[c]) for c in EgoStateColumn)
    ego = EgoState.from_yaw_rate(speed, accel, yaw_rate)
    result = planner.plan(sample.raster, int(sample.command), ego, road)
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
    if figure:
        from cogad.figures.plan import plot_plan

        print(f"wrote {plot_plan(sample, reader.bev_spec, result.output, h, figure, f'{split} sample {index}')}")
    return body


def run(args) -> int:
    plan_sample(args.data, args.split, args.index, args.checkpoint, args.mode, args.seed, args.boundaries, args.out,
                args.figure, args.time_budget, not args.no_sensor_occupancy)
    return EXIT_OK


def add_arguments(subparsers) -> None:
    pl = add_command(subparsers, "plan", "plan one dataset sample with the network and the safety layer; write JSON")
    pl.add_argument("--data", required=True, help="dataset folder")
    pl.add_argument("--split", default="test", help="split to read")
    pl.add_argument("--index", type=int, default=0, help="sample index in the split")
    pl.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="checkpoint folder")
    pl.add_argument("--mode", default="deterministic", choices=inference_modes(), help="inference mode")
    pl.add_argument("--seed", type=int, default=0, help="seed of the sampling modes")
    pl.add_argument("--boundaries", choices=BOUNDARY_SOURCES, default="none",
                    help="road boundaries for the safety layer's road check")
    pl.add_argument("--out", default="plan.json", help="JSON file to write")
    pl.add_argument("--figure", default=None, help="also draw the BEV plan figure to this PNG")
    pl.add_argument("--time-budget", type=non_negative_float, default=1.0,
                    help="safety layer budget [s]; offline the default is generous (a real-time 10 Hz loop leaves it "
                         "about 0.07, see `cogad bench stack`)")
    pl.add_argument("--no-sensor-occupancy", action="store_true", help=NO_OCCUPANCY_HELP)
    pl.set_defaults(func=run)
