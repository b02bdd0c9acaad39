"""`cogad train`: AdamW with cosine annealing, gradient clipping, an optional moving average of the
weights, validation each epoch, TensorBoard, atomic resumable checkpoints, and DistributedDataParallel
under torchrun (gloo on CPU, nccl on GPU).

Resuming restores the weights, the optimiser, the schedule and the position inside the epoch: the
sample order of an epoch is a pure function of (seed, epoch), so the run continues with the very
batch it would have seen next.
"""
from __future__ import annotations

import copy
import math
import os
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Subset
from tqdm import tqdm

from cogad.model.backends import resolve_device
from cogad.model.checkpoint import load_trainer_state, load_weights, read_config, save_checkpoint
from cogad.model.config import ConfigError, ModelConfig
from cogad.dataset.loader import DrivingDataset, collate_samples
from cogad.evaluation.open_loop.intent import IntentAccuracy
from cogad.figures.training import plot_learning_curves
from cogad.evaluation.open_loop.metrics import HORIZONS_S, STEPS_PER_S
from cogad.model.losses import LossWeights, compute_losses
from cogad.model.network import ADDABLE_OPTIONS, CogAD, anchor_frame_futures, route_points_of
from cogad.perception.ego_motion import EGO_MOTION_SCALE

LAST = "last"


@dataclass(frozen=True)
class TrainConfig:
    """epochs, batch_size per process; lr and weight_decay are the paper's. anchor_lr: the intent anchors
    move through L_k-means alone, in their own parameter group, because at the network's lr they would
    take ~10^5 steps to travel the tens of metres between futures. grad_clip: max norm of the network's
    gradients (VAD's 35). save_every_steps: a mid-epoch checkpoint for resuming. validate_every_steps: also
validate (and checkpoint) inside epochs, for a finer learning curve. max_samples_per_epoch /
    max_val_samples cap the epoch for quick runs (0 = all). ego_motion_noise: for a network that reads
    the ego motion, the CAN-bus signals it is fed in training are perturbed by Gaussian noise of this
    many times their typical magnitudes (EGO_MOTION_SCALE: 10 m/s, 2 m/s^2, 0.2 rad/s), its losses
    still scored against the true future. A network handed its exact speed learns to extrapolate it
    (the copycat problem: ChauffeurNet's past-motion dropout, and the ego-status shortcut of open-loop
    nuScenes planners); with the signals made unreliable it has to read the scene as well.
    Validation always feeds the true signals. 0: none (the default). ema_decay: validate and export
    an exponential moving average of the weights (`WeightAverage`) instead of the last step's; 0:
    none (the default). freeze_anchors: keep the intent anchors where the run starts them (the
    checkpoint's with init_from, else the K-means of the training split), neither refined online nor
    re-seeded, so that a fine-tune learns to score the intents its start was labelled with."""

    epochs: int = 8
    batch_size: int = 32
    lr: float = 4e-4
    anchor_lr: float = 0.05
    weight_decay: float = 0.01
    warmup_steps: int = 200
    grad_clip: float = 35.0
    seed: int = 0
    num_workers: int = 1
    save_every_steps: int = 200
    validate_every_steps: int = 0  # 0: validate at the end of each epoch only
    reseed_every_steps: int = 50
    max_samples_per_epoch: int = 0
    max_val_samples: int = 0
    threads: int = 0  # torch intra-op threads (0 = torch's default)
    ego_motion_noise: float = 0.0
    ema_decay: float = 0.0
    freeze_anchors: bool = False

    def validate(self) -> None:
        for name in ("epochs", "batch_size", "save_every_steps", "reseed_every_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("lr", "anchor_lr"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"TrainConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("weight_decay", "warmup_steps", "grad_clip", "num_workers", "max_samples_per_epoch",
                     "max_val_samples", "threads", "validate_every_steps", "ego_motion_noise"):
            if getattr(self, name) < 0:
                raise ConfigError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ConfigError(f"TrainConfig.ema_decay must be in [0, 1) (0: no moving average), got {self.ema_decay}")


class WeightAverage:
    """An exponential moving average of a model's weights (Polyak averaging, as YOLOv5's `ModelEMA`
    keeps one). In a 12-epoch fine-tune of the route-frame network, validation intent top-1 moved by
    up to 0.12 between validations half an epoch apart while the learning rate was high, and over
    0.773-0.801 in the last four epochs: the last step's weights are one draw from that spread.

    Every floating-point tensor of the state (the anchors and their usage included) is averaged,
    the others are copied. The decay ramps up as min(decay, (1 + n) / (10 + n)) over the n updates,
    so that the first steps do not pin the average to the weights it started from."""

    def __init__(self, model: CogAD, decay: float):
        self.decay = decay
        self.updates = 0
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        # a state_dict's tensors share storage with the module's; every edit of the model (the
        # optimiser, the anchors' re-seeding, loading a state) is in place, so the pairs stay valid
        self._pairs = list(zip(self.model.state_dict().values(), model.state_dict().values()))

    @torch.no_grad()
    def update(self) -> None:
        self.updates += 1
        decay = min(self.decay, (1 + self.updates) / (10 + self.updates))
        for average, current in self._pairs:
            if average.dtype.is_floating_point:
                average.lerp_(current, 1.0 - decay)
            else:
                average.copy_(current)

    def state(self) -> dict:
        return {"updates": self.updates,
                "weights": {k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()}}

    def load_state(self, state: dict) -> None:
        self.updates = int(state["updates"])
        self.model.load_state_dict(state["weights"])


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed() -> DistInfo:
    """Join the torchrun process group when WORLD_SIZE > 1; a single process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend)
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if backend == "nccl":
        torch.cuda.set_device(local)
    return DistInfo(dist.get_rank(), dist.get_world_size(), local)


def epoch_order(num_samples: int, seed: int, epoch: int, info: DistInfo, batch_size: int, cap: int) -> list[list[int]]:
    """This process's batches of one epoch: a seeded permutation, capped, cut into equal shares."""
    order = np.random.default_rng([seed, epoch]).permutation(num_samples)
    if cap:
        order = order[:cap]
    per_rank = len(order) // info.world_size  # equal shares keep DDP's collective calls in step
    mine = order[info.rank * per_rank:(info.rank + 1) * per_rank]
    usable = len(mine) // batch_size * batch_size
    return [mine[i:i + batch_size].tolist() for i in range(0, usable, batch_size)]


def lr_factor(step: int, total: int, warmup: int) -> float:
    """Linear warm-up, then cosine annealing to zero (the paper's schedule, VAD's warm-up)."""
    if warmup and step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(total - warmup, 1)
    return 0.5 * (1.0 + math.cos(math.pi * min(progress, 1.0)))


def noisy_ego_motion(motion: torch.Tensor | None, scale: float, seed: int, step: int) -> torch.Tensor | None:
    """The ego motion (B, 3) a training step feeds the network: perturbed by Gaussian noise of `scale`
    times each signal's typical magnitude (TrainConfig.ego_motion_noise), drawn from (seed, step) so
    that a resumed run feeds the very same; None or scale 0: as it is."""
    if motion is None or not scale:
        return motion
    generator = torch.Generator().manual_seed(seed * 1_000_003 + step)
    noise = torch.randn(motion.shape, generator=generator) * torch.tensor(EGO_MOTION_SCALE) * scale
    return motion + noise.to(motion.device, motion.dtype)


@torch.no_grad()
def validate_model(model: CogAD, loader: DataLoader, device: torch.device) -> dict[str, float]:
    """Deterministic-plan L2 (ST-P3 protocol) at 1/2/3 s and intent top-1 / top-3 accuracy."""
    model.eval()
    errors, full_masks, intent = [], [], IntentAccuracy()
    for batch in loader:
        batch = batch.to(device)
        out = model.run(batch)
        _, _, plan = out.select("deterministic")
        errors.append((plan - batch.ego_future[..., :2]).norm(dim=-1).cpu())
        full_masks.append(batch.ego_future_mask.all(-1).cpu())
        futures = anchor_frame_futures(model.config, batch.ego_future[..., :2], batch.route_points)
        intent.add(out.intent_logits, model.anchors.assign(futures, batch.ego_future_mask), batch.ego_future_mask.any(-1))
    model.train()
    err = torch.cat(errors)[torch.cat(full_masks)]
    result = {f"l2_{k}s": float(err[:, :STEPS_PER_S * k].mean()) for k in HORIZONS_S}
    result["l2_avg"] = float(np.mean([result[f"l2_{k}s"] for k in HORIZONS_S]))
    accuracy = intent.result()
    result["intent_top1"], result["intent_top3"] = accuracy["top1"], accuracy["top3"]
    return result


def training_futures(dataset: DrivingDataset, config: ModelConfig) -> torch.Tensor:
    """The complete ego futures (N, T, 2) [m] of a split, in the anchors' frame (the route's with the
    route-frame option): what the anchors are clustered from."""
    futures = np.asarray(dataset.reader.column("ego_future"))[..., :2]
    complete = np.asarray(dataset.reader.column("ego_future_mask")).all(-1)
    futures = torch.as_tensor(futures[complete], dtype=torch.float32)
    if not config.route_frame_plans:
        return futures
    route = torch.as_tensor(np.asarray(dataset.reader.column("route_points"))[complete], dtype=torch.float32)
    return anchor_frame_futures(config, futures, route)


def _param_groups(model: CogAD, config: TrainConfig) -> list[dict]:
    anchor_params = list(model.anchors.parameters())
    anchor_ids = {id(p) for p in anchor_params}
    network = [p for p in model.parameters() if id(p) not in anchor_ids]
    groups = [{"params": network, "lr": config.lr, "weight_decay": config.weight_decay, "base_lr": config.lr}]
    if config.freeze_anchors:
        for p in anchor_params:
            p.requires_grad_(False)
        return groups
    return groups + [{"params": anchor_params, "lr": config.anchor_lr, "weight_decay": 0.0, "base_lr": config.anchor_lr}]


def _broadcast_anchors(model: CogAD, info: DistInfo) -> None:
    """Re-seeding edits the anchors in place from a process's own batch; rank 0's choice wins."""
    if info.world_size > 1:
        dist.broadcast(model.anchors.anchors.data, 0)
        dist.broadcast(model.anchors.usage, 0)


def train(data_root: str | Path, out_dir: str | Path, model_config: ModelConfig, config: TrainConfig,
          resume: bool = True, device: str = "auto", progress: bool = True,
          init_from: str | Path | None = None) -> dict:
    """Train and return the final validation metrics. out_dir/last is the resumable checkpoint; out_dir/final
    the exported one (weights + config, no optimiser state). init_from: a checkpoint whose weights and
    anchors a fresh run starts from (fine-tuning: a new optimiser and a new schedule); its config must
    equal model_config. A run that resumes from out_dir/last ignores it."""
    config.validate()
    model_config.validate()
    if config.ego_motion_noise and not model_config.ego_motion_input:
        raise ConfigError("ego_motion_noise perturbs the CAN-bus signals of a network that reads them; this one is "
                          "the paper's setting (ego_motion_input false): drop the noise or train with --ego-motion")
    info = init_distributed()
    if config.threads:
        torch.set_num_threads(config.threads)
    dev = resolve_device(device)
    if dev.type == "cuda" and info.world_size > 1:
        dev = torch.device("cuda", info.local_rank)
    out_dir = Path(out_dir)
    train_set = DrivingDataset(data_root, "train")
    val_set = DrivingDataset(data_root, "val")
    model_config.check_against(train_set.reader.bev_spec)
    if len(train_set) < config.batch_size * info.world_size:
        raise ConfigError(f"the train split has {len(train_set)} samples, fewer than one batch per process "
                          f"({config.batch_size} x {info.world_size}); generate more data or lower --batch-size")

    torch.manual_seed(config.seed)
    model = CogAD(model_config).to(dev)
    optimizer = torch.optim.AdamW(_param_groups(model, config))
    step, start_epoch, history, state = 0, 0, [], None
    last = out_dir / LAST
    if resume and (last / "config.json").exists():
        saved_config, _ = read_config(last)
        if saved_config != model_config:
            raise ConfigError(f"{last} was trained with a different model config; pass the same preset and options, "
                              f"or a new --out folder (differences: "
                              f"{[k for k, v in saved_config.to_json().items() if model_config.to_json()[k] != v]})")
        load_weights(last, model)
        state = load_trainer_state(last)
        if state is not None:
            if len(state["optimizer"]["param_groups"]) != len(optimizer.param_groups):  # the anchors' group
                was = "with --freeze-anchors" if len(state["optimizer"]["param_groups"]) < len(optimizer.param_groups) \
                    else "without --freeze-anchors"
                raise ConfigError(f"{last} was trained {was}; resume it the same way, or pass a new --out folder")
            optimizer.load_state_dict(state["optimizer"])
            step, start_epoch = int(state["step"]), int(state["epoch"])
            history = [dict(zip(state["history_keys"], row)) for row in state["history"].tolist()]
            torch.set_rng_state(state["torch_rng"])
    if step == 0 and init_from is not None:
        start_config, _ = read_config(init_from)
        added = [name for name in ADDABLE_OPTIONS if getattr(model_config, name) and not getattr(start_config, name)]
        if replace(start_config, **{name: True for name in added}) != model_config:
            raise ConfigError(f"--init-from {init_from} has a different model config; train it with the same preset "
                              f"and options (differences: {[k for k, v in start_config.to_json().items() if model_config.to_json()[k] != v]})")
        # the anchors are parameters: they come with the weights
        load_weights(init_from, model, sum((ADDABLE_OPTIONS[name] for name in added), ()))
        if "route_frame_plans" in added and model_config.intent_uncertainty:
            # the checkpoint's anchors are ego-frame shapes; in the route frame they would bend twice
            model.anchors.initialise_from(training_futures(train_set, model_config), seed=config.seed)
    elif step == 0 and model_config.intent_uncertainty:
        model.anchors.initialise_from(training_futures(train_set, model_config), seed=config.seed)
    # after the weights are loaded or initialised, so that the average starts from them
    average = WeightAverage(model, config.ema_decay) if config.ema_decay else None
    if average is not None and state is not None and "weight_average" in state:
        average.load_state(state["weight_average"])
    batches_per_epoch = len(epoch_order(len(train_set), config.seed, 0, info, config.batch_size,
                                        config.max_samples_per_epoch))
    total_steps = batches_per_epoch * config.epochs
    wrapped = DistributedDataParallel(model) if info.world_size > 1 else model
    val_indices = range(min(len(val_set), config.max_val_samples) if config.max_val_samples else len(val_set))
    val_loader = DataLoader(Subset(val_set, list(val_indices)), batch_size=config.batch_size,
                            collate_fn=collate_samples, num_workers=0)
    writer = None
    if info.is_main:
        from torch.utils.tensorboard import SummaryWriter
        writer = SummaryWriter(str(out_dir / "tensorboard"))

    def trainer_state(epoch: int) -> dict:
        keys = sorted(history[0]) if history else []
        saved = {"optimizer": optimizer.state_dict(), "step": step, "epoch": epoch, "torch_rng": torch.get_rng_state(),
                 "history_keys": keys, "history": torch.tensor([[h[k] for k in keys] for h in history], dtype=torch.float64)}
        if average is not None:
            saved["weight_average"] = average.state()
        return saved

    def meta() -> dict:
        return {"train": asdict(config), "data_root": str(data_root), "step": step, "world_size": info.world_size,
                "init_from": None if init_from is None else str(init_from), "history": history}

    interval_sums = {"train_total": 0.0, "train_plan_reg": 0.0, "count": 0}

    def record_validation(epoch: float, started: float, seen: int) -> None:
        """Validate, append to the history (with the training loss since the last validation) and
        redraw the learning curves."""
        metrics = validate_model(model if average is None else average.model, val_loader, dev)
        count = max(interval_sums["count"], 1)
        metrics.update(epoch=epoch, step=step, samples_per_s=seen / max(time.perf_counter() - started, 1e-9),
                       lr=optimizer.param_groups[0]["lr"], train_total=interval_sums["train_total"] / count,
                       train_plan_reg=interval_sums["train_plan_reg"] / count)
        interval_sums.update(train_total=0.0, train_plan_reg=0.0, count=0)
        history.append(metrics)
        for name, value in metrics.items():
            writer.add_scalar(f"val/{name}", value, step)
        tqdm.write(f"epoch {epoch:.2f}: val L2 (ST-P3) 1s {metrics['l2_1s']:.2f} 2s {metrics['l2_2s']:.2f} "
                   f"3s {metrics['l2_3s']:.2f} m, intent top-1 {metrics['intent_top1']:.3f} "
                   f"top-3 {metrics['intent_top3']:.3f}, {metrics['samples_per_s']:.1f} samples/s")
        plot_learning_curves(history, out_dir / "learning_curves.png", f"{out_dir.name}: {model_config_label()}")

    def model_config_label() -> str:
        label = "ego motion (CAN bus)" if model_config.ego_motion_input else "paper setting (no ego state)"
        return (label + (", route points" if model_config.route_points_input else "")
                + (", plans in the route frame" if model_config.route_frame_plans else ""))

    weights = LossWeights()
    model.train()
    for epoch in range(start_epoch, config.epochs):
        batches = epoch_order(len(train_set), config.seed, epoch, info, config.batch_size, config.max_samples_per_epoch)
        done_in_epoch = step - epoch * batches_per_epoch
        batches = batches[done_in_epoch:]
        loader = DataLoader(train_set, batch_sampler=batches, collate_fn=collate_samples,
                            num_workers=config.num_workers, persistent_workers=False)
        bar = tqdm(loader, total=len(batches), desc=f"epoch {epoch + 1}/{config.epochs}", disable=not (progress and info.is_main),
                   initial=0, dynamic_ncols=True)
        started, seen = time.perf_counter(), 0
        for batch in bar:
            # every validate_every_steps counted from the epoch's start, so that the points keep their
            # place in every epoch (counted over the run, 281 steps in 561-step epochs validated at
            # step 562, one step after the epoch's end); not at the epoch's start (its end was just
            # validated), nor again right after a resume
            in_epoch = step - epoch * batches_per_epoch
            due = in_epoch and config.validate_every_steps and in_epoch % config.validate_every_steps == 0
            if info.is_main and due and not (history and history[-1]["step"] == step):
                record_validation(epoch + in_epoch / batches_per_epoch, started, seen)
                save_checkpoint(last, model, meta(), trainer_state(epoch))
            batch = batch.to(dev)
            factor = lr_factor(step, total_steps, config.warmup_steps)
            for group in optimizer.param_groups:
                group["lr"] = group["base_lr"] * factor
            motion = noisy_ego_motion(model.ego_motion_of(batch), config.ego_motion_noise, config.seed, step)
            out = wrapped(batch.raster, batch.command, motion, route_points_of(model_config, batch))  # through DDP, not model.run
            terms = compute_losses(model, out, batch, weights)
            optimizer.zero_grad(set_to_none=True)
            terms.total.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(optimizer.param_groups[0]["params"], config.grad_clip)
            optimizer.step()
            step += 1
            seen += batch.batch_size * info.world_size
            if step % config.reseed_every_steps == 0 and not config.freeze_anchors:
                valid = batch.ego_future_mask.all(-1)
                model.anchors.reseed_dead(anchor_frame_futures(model_config, batch.ego_future[..., :2],
                                                               batch.route_points)[valid])
                _broadcast_anchors(model, info)
            if average is not None:
                average.update()
            if info.is_main:
                scalars = terms.scalars()
                interval_sums["train_total"] += scalars["total"]
                interval_sums["train_plan_reg"] += scalars["plan_reg"]
                interval_sums["count"] += 1
                bar.set_postfix(loss=f"{scalars['total']:.2f}", plan=f"{scalars['plan_reg']:.2f}")
                if step % 10 == 0:
                    for name, value in scalars.items():
                        writer.add_scalar(f"loss/{name}", value, step)
                    writer.add_scalar("train/grad_norm", float(grad_norm), step)
                    writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], step)
                    writer.add_scalar("train/samples_per_s", seen / (time.perf_counter() - started), step)
                if step % config.save_every_steps == 0:
                    save_checkpoint(last, model, meta(), trainer_state(epoch))
        if info.is_main:
            record_validation(float(epoch + 1), started, seen)
            save_checkpoint(last, model, meta(), trainer_state(epoch + 1))
        if info.world_size > 1:
            dist.barrier()
    if info.is_main:
        save_checkpoint(out_dir / "final", model if average is None else average.model, meta())
        writer.close()
    if info.world_size > 1:
        dist.barrier()
        dist.destroy_process_group()
    return history[-1] if history else {}


def train_config_from(values: dict) -> TrainConfig:
    known = {f.name for f in fields(TrainConfig)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown TrainConfig keys {unknown}; valid keys: {sorted(known)}")
    return TrainConfig(**values)
