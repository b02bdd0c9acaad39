import pytest
import torch

from cogad.model.config import ConfigError, ModelConfig, paper_config, preset, small_config
from cogad.model.losses import compute_losses
from cogad.model.network import CogAD
from cogad.cli.train import ABLATIONS

from tests.model.batches import random_batch, tiny_config


def _check_contract(config: ModelConfig, batch_size: int = 2):
    torch.manual_seed(0)
    model = CogAD(config)
    batch = random_batch(config, batch_size)
    out = model.run(batch)
    out.validate()
    b, i, m, t = batch_size, config.intents, config.modes, config.future_steps
    assert out.trajectories.shape == (b, i, m, t, 2)
    assert out.intent_probs.shape == (b, i) and torch.allclose(out.intent_probs.sum(-1), torch.ones(b))
    assert out.mode_probs.shape == (b, i, m)
    assert out.forecasts.shape == (b, config.agent_queries, config.num_modes, t, 2)
    assert out.map.points.shape == (b, config.map_elements, config.map_points, 2)
    assert out.detections.scores.shape == (b, config.agent_queries)
    terms = compute_losses(model, out, batch)
    assert all(torch.isfinite(torch.as_tensor(v)) for v in terms.scalars().values())
    terms.total.backward()
    no_grad = [n for n, p in model.named_parameters()
               if p.grad is None or not torch.isfinite(p.grad).all() or p.grad.abs().sum() == 0]
    assert no_grad == []
    return out


def test_small_preset_contract():
    out = _check_contract(small_config())
    assert out.trajectories.shape[1:] == (30, 6, 6, 2)  # (B, intents, modes, T, 2)


def test_paper_preset_contract():
    # the paper's sizes at batch 1: the heaviest test here, run once
    out = _check_contract(paper_config(), batch_size=1)
    assert out.detections.boxes.shape == (1, 300, 4) and out.map.points.shape == (1, 100, 20, 2)


@pytest.mark.parametrize("ablation", ABLATIONS)
def test_every_ablation_keeps_the_contract(ablation):
    _check_contract(tiny_config(**{ablation: False}))


def test_ablation_shapes_follow_the_switches():
    assert _check_contract(tiny_config(intent_uncertainty=False)).trajectories.shape[1] == 1
    assert _check_contract(tiny_config(trajectory_uncertainty=False)).trajectories.shape[2] == 1


def test_ego_motion_option_changes_the_plan_and_is_required():
    config = tiny_config(ego_motion_input=True)
    _check_contract(config)
    model = CogAD(config).eval()
    batch = random_batch(config)
    with torch.no_grad():
        slow = model(batch.raster, batch.command, torch.tensor([[2.0, 0.0, 0.0]] * 2)).trajectories
        fast = model(batch.raster, batch.command, torch.tensor([[25.0, 0.0, 0.0]] * 2)).trajectories
        braking = model(batch.raster, batch.command, torch.tensor([[25.0, -4.0, 0.0]] * 2)).trajectories
        turning = model(batch.raster, batch.command, torch.tensor([[25.0, 0.0, 0.3]] * 2)).trajectories
    assert not torch.allclose(slow, fast) and not torch.allclose(fast, braking) and not torch.allclose(fast, turning)
    with pytest.raises(ValueError, match="ego_motion"):
        model(batch.raster, batch.command)
    with pytest.raises(ValueError, match="non-finite"):
        model(batch.raster, batch.command, torch.tensor([[float("nan"), 0.0, 0.0]] * 2))


def test_the_paper_setting_refuses_an_ego_state():
    config = tiny_config()
    model = CogAD(config).eval()
    batch = random_batch(config)
    with pytest.raises(ValueError, match="reads no ego state"):
        model(batch.raster, batch.command, batch.ego_state)


def test_wrong_raster_is_refused_with_the_expected_shape():
    model = CogAD(tiny_config())
    with pytest.raises(ValueError, match=r"expects a raster \(B, 11, 150, 96\)"):
        model(torch.zeros(1, 9, 150, 96), torch.zeros(1, dtype=torch.long))


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="dim"):
        small_config(dim=30)
    with pytest.raises(ConfigError, match="unknown ModelConfig keys"):
        ModelConfig.from_json({"dims": 3})
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("large")
    assert ModelConfig.from_json(small_config().to_json()) == small_config()


def test_inference_modes_pick_valid_plans_and_are_seeded():
    config = tiny_config()
    model = CogAD(config).eval()
    batch = random_batch(config, 4)
    with torch.no_grad():
        out = model(batch.raster, batch.command)
    for mode in ("deterministic", "intent-sampling", "trajectory-sampling", "dual-sampling"):
        a = out.select(mode, generator=torch.Generator().manual_seed(3))
        b = out.select(mode, generator=torch.Generator().manual_seed(3))
        assert all(torch.equal(x, y) for x, y in zip(a, b))
        intent, m, plan = a
        assert torch.equal(plan, out.trajectories[torch.arange(4), intent, m])
