import json

import pytest
import torch

from cogad.model.checkpoint import CheckpointError, load_model, load_weights, save_checkpoint
from cogad.model.losses import compute_losses
from cogad.model.network import CogAD
from cogad.training.trainer import TrainConfig, _param_groups

from tests.model.batches import random_batch, tiny_config


def test_tiny_model_overfits_a_tiny_batch():
    torch.manual_seed(0)
    config = tiny_config()
    model = CogAD(config)
    batch = random_batch(config, batch=8, seed=1)
    model.anchors.initialise_from(batch.ego_future[..., :2])  # as training starts them
    opt = torch.optim.AdamW(_param_groups(model, TrainConfig(anchor_lr=0.5)))
    model.anchors.usage_decay = 0.9  # find dead anchors within the short run, as training does over longer ones
    first = None
    for step in range(250):
        if step % 25 == 24:
            model.anchors.reseed_dead(batch.ego_future[..., :2])
        terms = compute_losses(model, model(batch.raster, batch.command), batch)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        first = first if first is not None else terms.total.item()
    assert terms.total.item() < first / 5, (first, terms.scalars())
    # the planner itself learnt the futures, not only the anchors
    assert terms.plan_reg.item() < 1.0, terms.scalars()


def test_checkpoint_round_trip_is_bit_exact(tmp_path):
    torch.manual_seed(0)
    config = tiny_config()
    model = CogAD(config).eval()
    save_checkpoint(tmp_path / "ck", model, meta={"note": "test"})
    loaded, meta = load_model(tmp_path / "ck")
    assert meta == {"note": "test"}
    for (name, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), name
    batch = random_batch(config)
    with torch.no_grad():
        assert torch.equal(model(batch.raster, batch.command).trajectories, loaded(batch.raster, batch.command).trajectories)
    assert not (tmp_path / "ck.tmp").exists() and not (tmp_path / "ck.old").exists()


def test_loading_into_a_mismatched_config_names_the_mismatch(tmp_path):
    save_checkpoint(tmp_path / "ck", CogAD(tiny_config()))
    with pytest.raises(CheckpointError, match=r"dim: checkpoint 32 vs model 64") as exc:
        load_weights(tmp_path / "ck", CogAD(tiny_config(dim=64)))
    assert "shape mismatches" in str(exc.value)


def test_damaged_checkpoints_are_refused_clearly(tmp_path):
    with pytest.raises(CheckpointError, match="config.json is missing"):
        load_model(tmp_path)
    save_checkpoint(tmp_path / "ck", CogAD(tiny_config()))
    weights = tmp_path / "ck" / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-3] ^= 0x01  # one flipped bit inside a tensor: still a readable safetensors file
    weights.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="does not match the sha256"):
        load_model(tmp_path / "ck")
    config = json.loads((tmp_path / "ck" / "config.json").read_text())
    del config["weights_sha256"]  # a checkpoint from before the digest: read as it is
    (tmp_path / "ck" / "config.json").write_text(json.dumps(config))
    load_model(tmp_path / "ck")
    weights.write_bytes(b"not a tensor file")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_model(tmp_path / "ck")
    (tmp_path / "ck" / "config.json").write_text(json.dumps({"format": 1, "model": {"dimension": 3}}))
    with pytest.raises(CheckpointError, match="unknown ModelConfig keys"):
        load_model(tmp_path / "ck")
