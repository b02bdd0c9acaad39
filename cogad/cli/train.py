"""`cogad train`: train the CogAD network (resumable; DDP under torchrun)."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from cogad.cli.common import (ALLOW_INCOMPLETE_HELP, DEVICE_HELP, EXIT_OK, add_command, non_negative_float,
                              non_negative_int, output_folder, positive_int)
from cogad.sim.commands import ROUTE_POINT_DISTANCES_M

ABLATIONS = ("bev_interaction", "instance_interaction", "intent_uncertainty", "trajectory_uncertainty", "bev_adapter",
             "mode_sharing", "bidirectional")
PRESETS = ("small", "paper")


def model_config(preset: str = "small", model_config_file: str | None = None, ablations: tuple[str, ...] = (),
                 ego_motion: bool = False, data: str | Path | None = None, route_points: bool = False,
                 route_frame: bool = False, motion_fit: bool = False):
    """The ModelConfig of a preset (or a JSON file), with the named ablation switches turned off. A
    preset reads the raster geometry of the dataset `data` when given (a JSON file states its own)."""
    from cogad.model.config import ModelConfig
    from cogad.model.config import preset as preset_config

    if model_config_file:
        config = ModelConfig.load(model_config_file)
    else:
        config = preset_config(preset)
        if data is not None:
            from cogad.dataset.shards import load_manifest
            from cogad.sim.raster import BevSpec

            config = config.for_bev(BevSpec.from_json(load_manifest(Path(data))["generator"]["bev"]))
    overrides = {name: False for name in ablations}
    if ego_motion:
        overrides["ego_motion_input"] = True
    if route_points or route_frame:
        overrides["route_points_input"] = True
    if route_frame:
        overrides["route_frame_plans"] = True
    if motion_fit:
        overrides["anchor_motion_fit"] = True
    return ModelConfig.from_json({**config.to_json(), **overrides})


def run(args) -> int:
    from cogad.dataset.shards import check_readable
    from cogad.model.config import ConfigError
    from cogad.training.trainer import TrainConfig, train

    config = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                         num_workers=args.loader_workers, max_samples_per_epoch=args.max_samples_per_epoch,
                         max_val_samples=args.max_val_samples, threads=args.threads,
                         save_every_steps=args.save_every, validate_every_steps=args.validate_every,
                         ego_motion_noise=args.ego_motion_noise, ema_decay=args.ema_decay,
                         freeze_anchors=args.freeze_anchors)
    ablations = tuple(name for name in ABLATIONS if getattr(args, f"no_{name}"))
    if args.init_from:
        from cogad.model.checkpoint import read_config

        network_config, _ = read_config(args.init_from)  # a CheckpointError names what is wrong with the folder
        if args.preset != "small" or args.model_config or ablations or args.ego_motion:
            raise ConfigError("--init-from takes the checkpoint's own model config (--route-points, --route-frame "
                              "and --motion-fit may add the route input, the route frame and the motion fit to it); "
                              "drop --preset, --model-config, --ego-motion and the ablation switches")
        if args.route_points or args.route_frame:
            network_config = replace(network_config, route_points_input=True)
        if args.route_frame:
            network_config = replace(network_config, route_frame_plans=True)
        if args.motion_fit:
            network_config = replace(network_config, anchor_motion_fit=True)
        network_config.validate()  # --motion-fit on a network without the ego motion is refused here
    else:
        network_config = model_config(args.preset, args.model_config, ablations, args.ego_motion, args.data,
                                      args.route_points, args.route_frame, args.motion_fit)
    check_readable(Path(args.data), ("train", "val"), args.allow_incomplete)
    metrics = train(Path(args.data), Path(args.out), network_config, config, resume=not args.restart,
                    device=args.device, progress=not args.quiet, init_from=args.init_from)
    if metrics:
        print(json.dumps(metrics, indent=1))
    print(f"checkpoint: {Path(args.out) / 'final'} (resumable state in {Path(args.out) / 'last'})")
    return EXIT_OK


def add_arguments(subparsers) -> None:
    tr = add_command(subparsers, "train", "train the CogAD network (resumable; DDP under torchrun)")
    tr.add_argument("--data", required=True, help="dataset folder from `cogad data generate`")
    tr.add_argument("--out", type=output_folder, required=True, help="run folder: last/ (resumable), final/, tensorboard/")
    tr.add_argument("--preset", choices=PRESETS, default="small", help="model size preset")
    tr.add_argument("--model-config", default=None, help="JSON file of ModelConfig fields (instead of --preset)")
    for name in ABLATIONS:
        tr.add_argument(f"--no-{name.replace('_', '-')}", action="store_true", help=f"ablation: switch off {name.replace('_', ' ')}")
    tr.add_argument("--ego-motion", action="store_true",
                    help="feed the CAN-bus speed, acceleration and yaw rate into the BEV as BEVFormer does (the "
                         "paper's setting feeds no ego state)")
    tr.add_argument("--route-points", action="store_true",
                    help=f"feed the route's lane centre {', '.join(f'{d:g}' for d in ROUTE_POINT_DISTANCES_M)} m "
                         "ahead to the ego queries beside the command (TransFuser's target points; the paper's "
                         "setting gives the command alone); with --init-from, adds the input to the checkpoint's "
                         "network, which starts out planning as before")
    tr.add_argument("--route-frame", action="store_true",
                    help="plan in the route's frame: the anchors and trajectory modes as distance along the route "
                         "points' polyline and offset to its left, mapped into the ego frame, so that a plan that "
                         "keeps to the route follows its bends (implies --route-points); with --init-from, the "
                         "anchors are clustered anew in that frame")
    tr.add_argument("--motion-fit", action="store_true",
                    help="with the ego motion: hand every ego query its anchor's offset from the ego's extrapolated "
                         "motion (speed, acceleration and yaw rate kept for 3 s), so that the intent head can tell "
                         "apart anchors that differ in speed; with --init-from, adds it to the checkpoint's "
                         "network, which starts out planning as before")
    tr.add_argument("--ego-motion-noise", type=non_negative_float, default=0.0, metavar="SCALE",
                    help="with a network that reads the ego motion: perturb the CAN-bus signals it is fed in "
                         "training by Gaussian noise of SCALE times their typical magnitudes (10 m/s, 2 m/s^2, "
                         "0.2 rad/s), so that it cannot just extrapolate its speed (validation feeds the true "
                         "ones; 0: none)")
    tr.add_argument("--ema-decay", type=non_negative_float, default=0.0, metavar="DECAY",
                    help="validate and export an exponential moving average of the weights with this decay per "
                         "step (for example 0.998, an average over about the last 500 steps), instead of the last "
                         "step's weights; must be below 1 (0: none)")
    tr.add_argument("--freeze-anchors", action="store_true",
                    help="keep the intent anchors where the run starts them (the checkpoint's with --init-from, "
                         "else the K-means of the training split): no online K-means refinement and no re-seeding")
    tr.add_argument("--init-from", default=None, metavar="CHECKPOINT",
                    help="fine-tune: start from this checkpoint's weights, anchors and model config, with a fresh "
                         "optimiser and learning-rate schedule")
    tr.add_argument("--epochs", type=positive_int, default=8, help="passes over the training split")
    tr.add_argument("--batch-size", type=positive_int, default=32, help="per process")
    tr.add_argument("--lr", type=float, default=4e-4, help="peak learning rate (AdamW)")
    tr.add_argument("--seed", type=int, default=0, help="seed of the initialisation and the sample order")
    tr.add_argument("--loader-workers", type=non_negative_int, default=1, help="data-loader worker processes")
    tr.add_argument("--threads", type=non_negative_int, default=0, help="torch threads (0: torch's default)")
    tr.add_argument("--max-samples-per-epoch", type=non_negative_int, default=0, help="cap per epoch (0: all)")
    tr.add_argument("--max-val-samples", type=non_negative_int, default=0, help="cap on validation samples (0: all)")
    tr.add_argument("--save-every", type=positive_int, default=200, help="steps between resumable checkpoints")
    tr.add_argument("--validate-every", type=non_negative_int, default=0,
                    help="also validate every N steps of each epoch, for a finer learning curve (0: per epoch only)")
    tr.add_argument("--device", default="auto", help=DEVICE_HELP)
    tr.add_argument("--allow-incomplete", action="store_true", help=ALLOW_INCOMPLETE_HELP)
    tr.add_argument("--restart", action="store_true", help="ignore out/last and start afresh")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=run)
