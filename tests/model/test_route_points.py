"""The route-points option: the route's lane centre at fixed distances ahead reaches the ego queries and
nothing before them; a fine-tune that adds it starts from the checkpoint's plans exactly; inputs the
network cannot read are refused by name; the data engine records the points the closed loop hands
over, in the keyframe's ego frame; the ONNX export takes them. With the route frame, the plans are
the same shapes bent along each route, and a fine-tune into it clusters its anchors there."""
import numpy as np
import pytest
import torch

from cogad.dataset.keyframes import make_sample
from cogad.dataset.sample import SampleLayout
from cogad.dataset.loader import DrivingDataset
from cogad.model.checkpoint import save_checkpoint
from cogad.model.config import ConfigError
from cogad.model.network import CogAD, network_inputs
from cogad.model.onnx import OnnxNetwork, export_model
from cogad.sim.commands import ROUTE_POINT_DISTANCES_M
from cogad.sim.raster import BevRenderer, BevSpec
from cogad.trajectory_planner.route_frame import from_ego
from cogad.training.trainer import training_futures
from tests.dataset.synthetic import constant_velocity_log
from tests.model.batches import negligible_fine_tune, random_batch, tiny_config
from tests.model.test_onnx import _assert_same


def _route_model(seed: int = 0, **overrides) -> CogAD:
    torch.manual_seed(seed)
    model = CogAD(tiny_config(route_points_input=True, **overrides)).eval()
    # away from the zero start, so that the points change what the network plans
    torch.nn.init.normal_(model.intent_planner.route_encoder.mlp[-1].weight, std=0.5)
    return model


@torch.no_grad()
def test_the_route_points_change_the_plans_and_leave_perception_alone():
    model = _route_model()
    batch = random_batch(model.config)
    raster, command, _, route = network_inputs(model.config, batch)
    other = route.clone()
    other[..., 1] += torch.tensor([-2.0, -6.0, -15.0, -25.0])  # the route turns right
    a, b = model(raster, command, route_points=route), model(raster, command, route_points=other)
    assert not torch.allclose(a.trajectories, b.trajectories)
    assert not torch.allclose(a.intent_logits, b.intent_logits)
    assert torch.equal(a.detections.boxes, b.detections.boxes)
    assert torch.equal(a.map.points, b.map.points)


def test_a_network_given_the_option_starts_out_planning_as_it_did_without_it(tiny_dataset, tmp_path):
    torch.manual_seed(0)
    base = CogAD(tiny_config()).eval()
    save_checkpoint(tmp_path / "base", base, {})
    # what could move the plans is the new input, not the optimiser
    tuned = negligible_fine_tune(tiny_dataset, tmp_path / "tuned", tiny_config(route_points_input=True), tmp_path / "base")
    assert tuned.config.route_points_input and tuned.intent_planner.route_encoder is not None
    batch = random_batch(base.config)
    with torch.no_grad():
        before = base(batch.raster, batch.command)
        after = tuned.eval()(*network_inputs(tuned.config, batch))
    torch.testing.assert_close(after.trajectories, before.trajectories, atol=1e-5, rtol=0.0)
    torch.testing.assert_close(after.intent_logits, before.intent_logits, atol=1e-5, rtol=0.0)


@torch.no_grad()
def test_route_points_the_network_cannot_read_are_refused_by_name():
    model = _route_model()
    batch = random_batch(model.config)
    with pytest.raises(ValueError, match="reads the route points"):
        model(batch.raster, batch.command)
    with pytest.raises(ValueError, match=r"route points must be \(B, 4, 2\)"):
        model(batch.raster, batch.command, route_points=batch.route_points[:, :2])
    bad = batch.route_points.clone()
    bad[0, 1, 0] = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        model(batch.raster, batch.command, route_points=bad)
    paper = CogAD(tiny_config()).eval()
    with pytest.raises(ValueError, match="command alone"):
        paper(batch.raster, batch.command, route_points=batch.route_points)


def test_a_keyframe_holds_the_route_points_in_its_ego_frame():
    log = constant_velocity_log(speed=10.0)
    spec = BevSpec()
    sample = make_sample(log, 30, BevRenderer(spec, log.road_map), SampleLayout())
    # the synthetic route runs along the ego's lane, straight ahead at each distance
    expected = np.stack([np.asarray(ROUTE_POINT_DISTANCES_M), np.zeros(len(ROUTE_POINT_DISTANCES_M))], 1)
    np.testing.assert_allclose(sample.route_points, expected, atol=1e-4)
    assert sample.route_points.dtype == np.float32


def test_the_onnx_export_takes_the_route_points_beside_the_ego_motion(tmp_path):
    model = _route_model(ego_motion_input=True)
    path = export_model(model, tmp_path / "route.onnx")
    network = OnnxNetwork(path)
    assert network.inputs == ("raster", "command", "ego_motion", "route_points")
    batch = random_batch(model.config, batch=3, seed=4)
    _assert_same(network, model, network_inputs(model.config, batch))


@pytest.mark.parametrize("planner", ["cogad-raw", "cogad-safe"])
def test_the_closed_loop_hands_a_route_points_network_its_points(planner, tmp_path):
    from cogad.evaluation.closed_loop.runner import EpisodeSpec, run_episode

    save_checkpoint(tmp_path / "route", _route_model(), {})
    # the network refuses a tick without its points: ticks that ran were handed them
    result = run_episode(EpisodeSpec(planner, "roundabout", 2_000_000, str(tmp_path / "route")), max_ticks=3)
    assert sum(result["statuses"].values()) == 3


@torch.no_grad()
def test_route_frame_plans_are_the_same_route_frame_shapes_bent_along_each_route():
    # the route encoder's last layer is zero: the ego queries do not see the route, so whatever bends
    # the plans is the frame alone
    torch.manual_seed(0)
    model = CogAD(tiny_config(route_points_input=True, route_frame_plans=True)).eval()
    batch = random_batch(model.config)
    raster, command, _, route = network_inputs(model.config, batch)
    straight = torch.tensor([10.0, 20.0, 40.0, 60.0])[None, :, None] * torch.tensor([1.0, 0.0])
    bend = straight.clone()
    bend[..., 1] = torch.tensor([1.0, 4.0, 16.0, 36.0])  # the route bends left
    ahead = model(raster, command, route_points=straight.expand_as(route).contiguous())
    bent = model(raster, command, route_points=bend.expand_as(route).contiguous())
    frame = from_ego(bent.trajectories.flatten(1, 3), bend.expand_as(route)).view_as(bent.trajectories)
    torch.testing.assert_close(frame, ahead.trajectories, atol=1e-3, rtol=0.0)
    far = ahead.trajectories[..., -1, 0] > 15.0  # plans that reach into the bend end left of the straight ones
    assert far.any() and (bent.trajectories[..., -1, 1][far] > ahead.trajectories[..., -1, 1][far] + 1.0).all()
    torch.testing.assert_close(bent.intent_logits, ahead.intent_logits)
    torch.testing.assert_close(bent.anchors, ahead.anchors)


def test_the_route_frame_needs_the_route_points():
    with pytest.raises(ConfigError, match="route_frame_plans.*route_points_input"):
        tiny_config(route_frame_plans=True)


def test_a_fine_tune_into_the_route_frame_clusters_its_anchors_anew_there(tiny_dataset, tmp_path):
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "base", _route_model(), {})
    tuned = negligible_fine_tune(tiny_dataset, tmp_path / "tuned", tiny_config(route_points_input=True, route_frame_plans=True),
                                 tmp_path / "base")
    assert tuned.config.route_frame_plans
    futures = training_futures(DrivingDataset(tiny_dataset, "train"), tuned.config)
    gap = (tuned.anchors.anchors.detach()[:, None] - futures[None]).norm(dim=-1).mean(-1).min(dim=1).values
    assert gap.max() < 3.0, gap


def test_the_onnx_export_bends_the_plans_as_torch_does(tmp_path):
    model = _route_model(route_frame_plans=True)
    network = OnnxNetwork(export_model(model, tmp_path / "frame.onnx"))
    batch = random_batch(model.config, batch=3, seed=5)
    raster, command, motion, route = network_inputs(model.config, batch)
    route = route.clone()
    route[..., 1] = torch.tensor([1.0, 4.0, 16.0, 36.0])  # through the bend, not along a straight route
    _assert_same(network, model, (raster, command, motion, route))
