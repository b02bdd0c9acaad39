"""cogad train: resuming after an interruption continues exactly; bad configs are refused; DDP with
two gloo processes trains and writes one checkpoint."""
import json
import os
import subprocess
import sys

import pytest
import torch
from safetensors.torch import load_file

import cogad.training.trainer as training
from cogad.dataset.loader import DrivingDataset
from cogad.model.checkpoint import load_model
from cogad.model.config import ConfigError
from cogad.model.network import CogAD
from cogad.training.trainer import TrainConfig, train

from tests.model.batches import tiny_config

QUICK = dict(epochs=2, batch_size=4, max_samples_per_epoch=12, max_val_samples=8, num_workers=0, save_every_steps=2,
             warmup_steps=2)


def _weights(folder):
    return load_file(str(folder / "model.safetensors"))


def _train_interrupted_then_resumed(data, folder, config, train_config, monkeypatch) -> dict:
    """Train into folder, interrupted after the step-2 checkpoint (during epoch 2), then rerun the
    same command to resume; returns the resumed run's final metrics."""
    real = training.compute_losses
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(training, "compute_losses", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(data, folder, config, train_config, progress=False)
    monkeypatch.setattr(training, "compute_losses", real)
    return train(data, folder, config, train_config, progress=False)


def test_resume_after_interruption_matches_an_uninterrupted_run(tiny_dataset, tmp_path, monkeypatch):
    config = tiny_config()
    train(tiny_dataset, tmp_path / "straight", config, TrainConfig(**QUICK), progress=False)

    metrics = _train_interrupted_then_resumed(tiny_dataset, tmp_path / "resumed", config, TrainConfig(**QUICK),
                                              monkeypatch)
    a, b = _weights(tmp_path / "straight" / "final"), _weights(tmp_path / "resumed" / "final")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert set(metrics) >= {"l2_1s", "l2_3s", "intent_top1", "intent_top3"}
    meta = json.loads((tmp_path / "resumed" / "final" / "config.json").read_text())["meta"]
    assert len(meta["history"]) == 2 and meta["step"] == 6
    assert any(p.name.startswith("events") for p in (tmp_path / "resumed" / "tensorboard").iterdir())


def test_mid_epoch_validation_draws_the_learning_curves_and_resumes_without_repeats(tiny_dataset, tmp_path):
    quick = TrainConfig(**{**QUICK, "validate_every_steps": 2})
    train(tiny_dataset, tmp_path / "run", tiny_config(ego_motion_input=True), quick, progress=False)
    meta = json.loads((tmp_path / "run" / "final" / "config.json").read_text())["meta"]
    history = meta["history"]
    # 3 steps an epoch, every 2 steps counted from each epoch's start: a mid-epoch row at step 2 and
    # 5, an epoch row at 3 and 6 (counted over the run, the second mid-epoch row fell at step 4, one
    # step after the first epoch's end)
    assert [h["step"] for h in history] == [2, 3, 5, 6]
    assert history[0]["epoch"] == pytest.approx(2 / 3) and history[1]["epoch"] == 1.0
    assert history[2]["epoch"] == pytest.approx(5 / 3)
    assert all(h["train_total"] > 0 and "lr" in h for h in history)
    png = tmp_path / "run" / "learning_curves.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the anchors started from k-means of the training futures: each lies among the futures
    model, _ = load_model(tmp_path / "run" / "final")
    futures = training.training_futures(DrivingDataset(tiny_dataset, "train"), model.config)
    gap = (model.anchors.anchors.detach()[:, None] - futures[None]).norm(dim=-1).mean(-1).min(dim=1).values
    assert gap.max() < 3.0, gap


def test_resuming_with_another_model_config_is_refused(tiny_dataset, tmp_path):
    train(tiny_dataset, tmp_path / "run", tiny_config(), TrainConfig(**{**QUICK, "epochs": 1}), progress=False)
    with pytest.raises(ConfigError, match="different model config.*dim"):
        train(tiny_dataset, tmp_path / "run", tiny_config(dim=64), TrainConfig(**QUICK), progress=False)


def test_fine_tuning_starts_from_the_checkpoint_and_refuses_another_config(tiny_dataset, tmp_path):
    one_epoch = TrainConfig(**{**QUICK, "epochs": 1})
    train(tiny_dataset, tmp_path / "base", tiny_config(), one_epoch, progress=False)
    base = _weights(tmp_path / "base" / "final")
    # at a negligible learning rate the tuned weights stay the base's: they were loaded, and the
    # anchors were not re-clustered by a fresh k-means
    train(tiny_dataset, tmp_path / "tuned", tiny_config(), TrainConfig(**{**QUICK, "epochs": 1, "lr": 1e-9,
                                                                          "anchor_lr": 1e-9}),
          progress=False, init_from=tmp_path / "base" / "final")
    tuned = _weights(tmp_path / "tuned" / "final")
    moved = [k for k in base if not k.endswith("anchors.usage") and not torch.allclose(tuned[k], base[k], atol=1e-4)]
    assert not moved, moved
    meta = json.loads((tmp_path / "tuned" / "final" / "config.json").read_text())["meta"]
    assert meta["init_from"].endswith("final") and meta["step"] == 3
    with pytest.raises(ConfigError, match="different model config.*dim"):
        train(tiny_dataset, tmp_path / "other", tiny_config(dim=64), one_epoch, progress=False,
              init_from=tmp_path / "base" / "final")


def test_frozen_anchors_stay_where_the_run_starts_them(tiny_dataset, tmp_path):
    """With freeze_anchors, a fine-tune moves the network's weights and not the checkpoint's anchors
    (neither the online K-means step nor the re-seeding, here due at every step); without it, the
    same fine-tune moves them. A run resumed with the other setting is refused by name."""
    one_epoch = TrainConfig(**{**QUICK, "epochs": 1})
    train(tiny_dataset, tmp_path / "base", tiny_config(), one_epoch, progress=False)
    base = _weights(tmp_path / "base" / "final")
    for name, freeze in (("frozen", True), ("refined", False)):
        train(tiny_dataset, tmp_path / name, tiny_config(),
              TrainConfig(**{**QUICK, "reseed_every_steps": 1, "freeze_anchors": freeze}), progress=False,
              init_from=tmp_path / "base" / "final")
    frozen, refined = _weights(tmp_path / "frozen" / "final"), _weights(tmp_path / "refined" / "final")
    anchors = next(k for k in base if k.endswith("anchors.anchors"))
    assert torch.equal(frozen[anchors], base[anchors])
    assert not torch.allclose(refined[anchors], base[anchors], atol=1e-4)
    assert any(not torch.allclose(frozen[k], base[k], atol=1e-4) for k in base if "anchors" not in k)
    for name, freeze in (("frozen", False), ("refined", True)):
        with pytest.raises(ConfigError, match="freeze-anchors"):
            train(tiny_dataset, tmp_path / name, tiny_config(), TrainConfig(**{**QUICK, "freeze_anchors": freeze}),
                  progress=False)


def test_bad_train_config_names_the_field():
    with pytest.raises(ConfigError, match="batch_size"):
        TrainConfig(batch_size=0).validate()


def test_ddp_with_two_gloo_processes(tiny_dataset, tmp_path):
    cfg = tmp_path / "model.json"
    cfg.write_text(json.dumps(tiny_config().to_json()))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29533",
           "-m", "cogad.cli", "train", "--data", str(tiny_dataset), "--out", str(tmp_path / "ddp"), "--model-config", str(cfg),
           "--epochs", "1", "--batch-size", "2", "--max-samples-per-epoch", "8", "--max-val-samples", "4",
           "--loader-workers", "0", "--quiet", "--device", "cpu"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    meta = json.loads((tmp_path / "ddp" / "final" / "config.json").read_text())["meta"]
    assert meta["world_size"] == 2 and meta["step"] == 2  # 8 samples, 2 processes x batch 2


def test_ego_motion_noise_perturbs_what_the_network_is_fed_and_nothing_else(tiny_dataset, tmp_path, monkeypatch):
    """With ego_motion_noise the network is fed the CAN-bus signals plus noise of the configured
    scale, the same draw on a resumed step; the losses still see the batch's true ego state, and
    without the option the network is fed exactly that."""
    torch.manual_seed(0)
    true = torch.tensor([[20.0, 0.5, 0.01]]).repeat(4000, 1)
    fed = training.noisy_ego_motion(true, 0.2, seed=3, step=7)
    spread = (fed - true).std(0)
    assert torch.allclose(spread, torch.tensor([2.0, 0.4, 0.04]), rtol=0.08), spread
    assert torch.equal(fed, training.noisy_ego_motion(true, 0.2, seed=3, step=7))
    assert not torch.equal(fed, training.noisy_ego_motion(true, 0.2, seed=3, step=8))
    assert training.noisy_ego_motion(true, 0.0, 3, 7) is true and training.noisy_ego_motion(None, 0.2, 3, 7) is None

    seen = []
    real_losses = training.compute_losses

    def recording_losses(model, out, batch, weights):
        seen.append(batch.ego_state[:, :3].clone())
        return real_losses(model, out, batch, weights)

    fed_to_network = []
    real_forward = CogAD.forward

    def recording_forward(self, raster, command, ego_motion=None, route_points=None):
        if self.training:
            fed_to_network.append(ego_motion.clone())
        return real_forward(self, raster, command, ego_motion, route_points)

    monkeypatch.setattr(training, "compute_losses", recording_losses)
    monkeypatch.setattr(CogAD, "forward", recording_forward)
    one_epoch = {**QUICK, "epochs": 1}
    train(tiny_dataset, tmp_path / "noisy", tiny_config(ego_motion_input=True),
          TrainConfig(**one_epoch, ego_motion_noise=0.5), progress=False)
    assert seen and len(seen) == len(fed_to_network)
    assert all(not torch.allclose(f, s) for f, s in zip(fed_to_network, seen))
    seen.clear()
    fed_to_network.clear()
    train(tiny_dataset, tmp_path / "clean", tiny_config(ego_motion_input=True), TrainConfig(**one_epoch), progress=False)
    assert seen and len(seen) == len(fed_to_network)
    assert all(torch.equal(f, s) for f, s in zip(fed_to_network, seen))
    with pytest.raises(ConfigError, match="ego_motion_noise"):
        TrainConfig(ego_motion_noise=-0.1).validate()
    with pytest.raises(ConfigError, match="paper's setting"):  # a network that reads no ego motion
        train(tiny_dataset, tmp_path / "paper", tiny_config(), TrainConfig(**one_epoch, ego_motion_noise=0.2),
              progress=False)


def test_the_weight_average_is_the_decayed_mean_of_the_weights():
    model = CogAD(tiny_config())
    average = training.WeightAverage(model, decay=0.5)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    with torch.no_grad():
        for p in model.parameters():
            p.add_(1.0)
    average.update()
    ramp = min(0.5, 2 / 11)  # the first update's decay is the ramp's
    averaged = average.model.state_dict()
    for name, p in model.named_parameters():
        assert torch.allclose(averaged[name], before[name] + (1 - ramp), atol=1e-6), name
        assert not averaged[name].requires_grad
    with torch.no_grad():
        for p in model.parameters():
            p.add_(1.0)
    for _ in range(50):  # once the ramp has passed the decay, each update moves halfway
        average.update()
    name, p = next(iter(model.named_parameters()))
    assert torch.allclose(average.model.state_dict()[name], p.detach(), atol=1e-5)
    with pytest.raises(ConfigError, match="ema_decay"):
        TrainConfig(ema_decay=1.0).validate()


def test_a_run_with_the_weight_average_exports_it_and_resumes_it_exactly(tiny_dataset, tmp_path, monkeypatch):
    config, train_config = tiny_config(), TrainConfig(**QUICK, ema_decay=0.9)
    train(tiny_dataset, tmp_path / "straight", config, train_config, progress=False)
    _train_interrupted_then_resumed(tiny_dataset, tmp_path / "resumed", config, train_config, monkeypatch)
    a, b = _weights(tmp_path / "straight" / "final"), _weights(tmp_path / "resumed" / "final")
    assert all(torch.equal(a[k], b[k]) for k in a)
    # final/ holds the average, last/ the weights the optimiser reached
    raw = _weights(tmp_path / "straight" / "last")
    assert any(not torch.equal(a[k], raw[k]) for k in a if a[k].is_floating_point())
