"""Each ablation switch means what the paper's does: it changes what it should and nothing else.

Perception is compared between the full model and an ablated one that shares its weights (every
parameter of the same name and shape copied over), so that "nothing else" is an equality.
"""
from dataclasses import replace

import pytest
import torch

from cogad.model.network import CogAD
from tests.model.batches import random_batch, tiny_config

PLANNING_SWITCHES = ("bev_interaction", "instance_interaction", "intent_uncertainty", "trajectory_uncertainty",
                     "mode_sharing", "bidirectional")


def _model(**overrides) -> CogAD:
    torch.manual_seed(0)
    return CogAD(tiny_config(**overrides)).eval()


def _sharing_weights(full: CogAD, **overrides) -> CogAD:
    ablated = CogAD(tiny_config(**overrides)).eval()
    mine = ablated.state_dict()
    shared = {k: v for k, v in full.state_dict().items() if k in mine and mine[k].shape == v.shape}
    ablated.load_state_dict({**mine, **shared})
    return ablated


def _with_constant_instances(model: CogAD):
    """Hooks that replace the detector's and the mapper's instance features by a constant."""
    def constant(module, inputs, output):
        return replace(output, features=torch.full_like(output.features, 0.3))
    return [model.detector.register_forward_hook(constant), model.mapper.register_forward_hook(constant)]


@torch.no_grad()
def _ego_instances(model: CogAD, raster, command):
    seen = {}
    handle = model.intent_planner.register_forward_hook(lambda m, i, o: seen.update(ego=o.ego_instances))
    model(raster, command)
    handle.remove()
    return seen["ego"]


@pytest.mark.parametrize("switch", PLANNING_SWITCHES)
@torch.no_grad()
def test_a_planning_switch_leaves_perception_alone(switch):
    full = _model()
    ablated = _sharing_weights(full, **{switch: False})
    batch = random_batch(full.config)
    a, b = full(batch.raster, batch.command), ablated(batch.raster, batch.command)
    assert torch.equal(a.detections.boxes, b.detections.boxes)
    assert torch.equal(a.map.points, b.map.points)


@torch.no_grad()
def test_intent_is_scored_after_the_instance_interaction():
    model = _model()
    batch = random_batch(model.config)
    before = model(batch.raster, batch.command).intent_logits
    handles = _with_constant_instances(model)
    after = model(batch.raster, batch.command).intent_logits
    for h in handles:
        h.remove()
    assert not torch.allclose(before, after)


@torch.no_grad()
def test_without_instance_interaction_the_plan_ignores_the_instances():
    model = _model(instance_interaction=False)
    batch = random_batch(model.config)
    before = model(batch.raster, batch.command)
    handles = _with_constant_instances(model)
    after = model(batch.raster, batch.command)
    for h in handles:
        h.remove()
    assert torch.equal(before.intent_logits, after.intent_logits)
    assert torch.equal(before.trajectories, after.trajectories)


@torch.no_grad()
def test_without_bev_interaction_the_ego_queries_skip_the_bev_but_the_intents_still_see_the_scene():
    batch = random_batch(tiny_config())
    other_raster = torch.roll(batch.raster, 7, dims=-1)
    ablated = _model(bev_interaction=False)
    assert ablated.ego_adapter is None
    assert torch.equal(_ego_instances(ablated, batch.raster, batch.command),
                       _ego_instances(ablated, other_raster, batch.command))
    # through the agent and map instances, the scene still reaches the intent scores
    assert not torch.allclose(ablated(batch.raster, batch.command).intent_logits,
                              ablated(other_raster, batch.command).intent_logits)
    full = _model()
    assert not torch.allclose(_ego_instances(full, batch.raster, batch.command),
                              _ego_instances(full, other_raster, batch.command))


@torch.no_grad()
def test_without_intent_uncertainty_one_anchor_and_no_intent_scores():
    model = _model(intent_uncertainty=False)
    out = model(*(lambda b: (b.raster, b.command))(random_batch(model.config)))
    assert out.trajectories.shape[1:3] == (1, model.config.num_modes)
    assert torch.equal(out.intent_logits, torch.zeros_like(out.intent_logits))


@torch.no_grad()
def test_without_trajectory_uncertainty_the_ego_has_one_mode_and_forecasting_keeps_all():
    model = _model(trajectory_uncertainty=False)
    out = model(*(lambda b: (b.raster, b.command))(random_batch(model.config)))
    assert out.trajectories.shape[2] == 1
    assert out.forecasts.shape[2] == out.forecast_logits.shape[2] == model.config.num_modes


@torch.no_grad()
def test_without_bev_adapters_every_task_reads_the_bev_itself():
    model = _model(bev_adapter=False)
    bev = torch.randn(1, model.config.dim, model.config.bev_h, model.config.bev_w)
    for adapter in (model.agent_adapter, model.map_adapter, model.ego_adapter):
        assert torch.equal(adapter(bev), bev)
    full = _model()
    assert not torch.equal(full.agent_adapter(bev), bev)


@torch.no_grad()
def test_without_mode_sharing_the_forecasts_have_their_own_mode_embeddings():
    batch = random_batch(tiny_config())

    def forecasts_change_with_the_ego_table(model: CogAD) -> bool:
        before = model(batch.raster, batch.command).forecasts
        model.interaction.mode_embeddings.add_(1.0)
        after = model(batch.raster, batch.command).forecasts
        model.interaction.mode_embeddings.sub_(1.0)
        return not torch.allclose(before, after)

    # one-way interaction, so that the ego's table could reach the forecasts only by being shared
    assert forecasts_change_with_the_ego_table(_model(bidirectional=False))
    assert not forecasts_change_with_the_ego_table(_model(bidirectional=False, mode_sharing=False))


@torch.no_grad()
def test_one_way_interaction_keeps_the_ego_out_of_the_forecasts():
    batch = random_batch(tiny_config())
    other_command = (batch.command + 1) % 3  # changes the ego queries only

    def forecasts_follow_the_ego(model: CogAD) -> bool:
        return not torch.allclose(model(batch.raster, batch.command).forecasts,
                                  model(batch.raster, other_command).forecasts)

    assert forecasts_follow_the_ego(_model())
    assert not forecasts_follow_the_ego(_model(bidirectional=False))
