"""The motion-fit option: the extrapolated ego motion is the kinematics it says, each anchor's offset
from it reaches that anchor's ego query and nothing before the queries, a fine-tune that adds it
starts from the checkpoint's plans exactly, it is refused without the ego motion, and the ONNX export
computes it as torch does."""
import math

import pytest
import torch

from cogad.intent_planner.ego_planner import extrapolated_motion
from cogad.model.checkpoint import save_checkpoint
from cogad.model.config import ConfigError
from cogad.model.network import CogAD, network_inputs
from cogad.model.onnx import OnnxNetwork, export_model
from tests.model.batches import negligible_fine_tune, random_batch, tiny_config
from tests.model.test_onnx import _assert_same


def test_the_extrapolation_keeps_speed_brakes_to_a_standstill_and_turns_at_the_yaw_rate():
    steps = torch.arange(1, 7) * 0.5
    cruise = extrapolated_motion(torch.tensor([[10.0, 0.0, 0.0]]), 6)[0]
    torch.testing.assert_close(cruise[:, 0], 10.0 * steps)
    torch.testing.assert_close(cruise[:, 1], torch.zeros(6))
    speeding = extrapolated_motion(torch.tensor([[10.0, 2.0, 0.0]]), 6)[0]
    torch.testing.assert_close(speeding[:, 0], 10.0 * steps + steps ** 2, rtol=1e-5, atol=1e-4)
    # 8 m/s at -4 m/s^2 stops after 2 s and 8 m, and stays there instead of reversing
    braking = extrapolated_motion(torch.tensor([[8.0, -4.0, 0.0]]), 6)[0]
    torch.testing.assert_close(braking[3:, 0], torch.full((3,), 8.0), rtol=0.0, atol=1e-4)
    assert (braking[1:, 0] >= braking[:-1, 0]).all()
    # 10 m/s at 0.2 rad/s is a 50 m circle: after 3 s the heading is 0.6 rad
    turning = extrapolated_motion(torch.tensor([[10.0, 0.0, 0.2]]), 6)[0, -1]
    expected = torch.tensor([50.0 * math.sin(0.6), 50.0 * (1 - math.cos(0.6))])
    torch.testing.assert_close(turning, expected, rtol=0.0, atol=0.02)


def _fit_model(seed: int = 0, **overrides) -> CogAD:
    torch.manual_seed(seed)
    model = CogAD(tiny_config(ego_motion_input=True, anchor_motion_fit=True, **overrides)).eval()
    # away from the zero start, so that the fit changes what the network plans
    torch.nn.init.normal_(model.intent_planner.motion_fit_encoder.mlp[-1].weight, std=0.5)
    return model


@pytest.mark.parametrize("route_frame", [False, True])
@torch.no_grad()
def test_the_fit_reaches_the_ego_queries_and_leaves_perception_alone(route_frame):
    overrides = dict(route_points_input=True, route_frame_plans=True) if route_frame else {}
    model = _fit_model(**overrides)
    batch = random_batch(model.config)
    inputs = network_inputs(model.config, batch)
    with_fit = model(*inputs)
    torch.nn.init.zeros_(model.intent_planner.motion_fit_encoder.mlp[-1].weight)
    without = model(*inputs)
    assert not torch.allclose(with_fit.intent_logits, without.intent_logits)
    assert not torch.allclose(with_fit.trajectories, without.trajectories)
    assert torch.equal(with_fit.detections.boxes, without.detections.boxes)
    assert torch.equal(with_fit.map.points, without.map.points)
    torch.testing.assert_close(with_fit.anchors, without.anchors)


def test_the_fit_needs_the_ego_motion():
    with pytest.raises(ConfigError, match="anchor_motion_fit.*ego_motion_input"):
        tiny_config(anchor_motion_fit=True)


def test_a_network_given_the_fit_starts_out_planning_as_it_did_without_it(tiny_dataset, tmp_path):
    torch.manual_seed(0)
    base = CogAD(tiny_config(ego_motion_input=True)).eval()
    save_checkpoint(tmp_path / "base", base, {})
    # what could move the plans is the new encoder, which starts at zero
    tuned = negligible_fine_tune(tiny_dataset, tmp_path / "tuned", tiny_config(ego_motion_input=True, anchor_motion_fit=True),
                                 tmp_path / "base")
    assert tuned.config.anchor_motion_fit and tuned.intent_planner.motion_fit_encoder is not None
    batch = random_batch(base.config)
    with torch.no_grad():
        before = base(*network_inputs(base.config, batch))
        after = tuned.eval()(*network_inputs(tuned.config, batch))
    torch.testing.assert_close(after.trajectories, before.trajectories, atol=1e-5, rtol=0.0)
    torch.testing.assert_close(after.intent_logits, before.intent_logits, atol=1e-5, rtol=0.0)


def test_the_onnx_export_computes_the_fit_as_torch_does(tmp_path):
    model = _fit_model(route_points_input=True, route_frame_plans=True)
    network = OnnxNetwork(export_model(model, tmp_path / "fit.onnx"))
    batch = random_batch(model.config, batch=3, seed=6)
    raster, command, motion, route = network_inputs(model.config, batch)
    motion = motion.clone()
    motion[:, 1] = torch.tensor([-3.0, 0.5, 1.5])  # one brakes to a standstill inside the horizon
    motion[:, 2] = torch.tensor([0.1, -0.05, 0.0])
    _assert_same(network, model, (raster, command, motion, route))
