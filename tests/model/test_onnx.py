"""The ONNX export: onnxruntime answers as torch does (within 1e-4 of each output's scale) on random and on
recorded inputs, for both shipped networks; the stack drives with the export; what is not an export
of ours is refused by name."""
import numpy as np
import pytest
import torch

from cogad import SHIPPED_CHECKPOINTS, shipped_checkpoint
from cogad.cli import main
from cogad.dataset.loader import collate_samples
from cogad.dataset.shards import ShardReader
from cogad.model.backends import load_network, network_digest
from cogad.model.checkpoint import CheckpointError, load_model
from cogad.model.network import network_inputs
from cogad.model.onnx import OUTPUT_NAMES, TOLERANCE, OnnxNetwork, example_inputs, flatten_output, output_scale
from cogad.safety.types import EgoState
from cogad.stack.planner import NetworkPlanner, stack_safety_layer


@pytest.fixture(scope="module", params=SHIPPED_CHECKPOINTS)
def exported(request, tmp_path_factory):
    """(checkpoint folder, its .onnx export written by the CLI)."""
    folder = shipped_checkpoint(request.param)
    path = tmp_path_factory.mktemp("onnx") / f"{request.param}.onnx"
    assert main(["export", "onnx", "--checkpoint", str(folder), "--out", str(path)]) == 0
    return folder, path


def _assert_same(network, model, inputs):
    with torch.no_grad():
        expected = flatten_output(model(*inputs))
    got = flatten_output(network(*inputs))
    for name, g, e in zip(OUTPUT_NAMES, got, expected):
        assert g.shape == e.shape, name
        torch.testing.assert_close(g, e, atol=TOLERANCE * output_scale(e), rtol=0.0,
                                   msg=lambda m, name=name: f"{name}: {m}")


def test_onnxruntime_matches_torch_on_random_inputs_at_any_batch(exported):
    folder, path = exported
    network, (model, _) = OnnxNetwork(path), load_model(folder)
    assert network.config == model.config
    for batch, seed in ((1, 11), (5, 12)):  # neither is the traced batch of 2
        _assert_same(network, model, example_inputs(model.config, batch, seed))


def test_onnxruntime_matches_torch_on_recorded_samples(exported, tiny_dataset):
    folder, path = exported
    network, (model, _) = OnnxNetwork(path), load_model(folder)
    reader = ShardReader(tiny_dataset, "test")
    batch = collate_samples([reader[i] for i in range(0, len(reader), max(1, len(reader) // 4))])
    _assert_same(network, model, network_inputs(model.config, batch))


def test_the_stack_plans_with_the_export_as_with_torch(exported, tiny_dataset):
    folder, path = exported
    sample = ShardReader(tiny_dataset, "test")[3]
    ego = EgoState.from_yaw_rate(*(float(v) for v in sample.ego_state[:3]))
    # no wall-clock budget: under load a budgeted layer may fall back in one run and not the other
    plans = [NetworkPlanner.from_checkpoint(source, device="cpu", safety=stack_safety_layer(0.0), tick_s=None)
             .plan(sample.raster, int(sample.command), ego, route_points=sample.route_points) for source in (folder, path)]
    assert np.allclose(plans[0].raw, plans[1].raw, atol=1e-3)
    assert plans[0].intent == plans[1].intent and plans[0].handoff.status == plans[1].handoff.status
    # the closed loop's cache tells the two apart: an export computes within tolerance, not bit for bit
    assert network_digest(path) != network_digest(folder) != ""


def test_files_that_are_not_our_exports_are_refused(tmp_path):
    import onnx
    from onnx import TensorProto, helper

    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a graph")
    with pytest.raises(CheckpointError, match="not an ONNX graph"):
        OnnxNetwork(garbage)
    foreign = tmp_path / "foreign.onnx"
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])
    # stamped with an opset onnxruntime runs (onnx's newest can be ahead of it: onnx 1.24 stamps 29,
    # onnxruntime 1.32 runs up to 28), so that the graph loads and is refused for not being ours
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), foreign)
    with pytest.raises(CheckpointError, match="cogad export onnx"):
        OnnxNetwork(foreign)
    with pytest.raises(CheckpointError, match="no such ONNX file"):
        load_network(tmp_path / "missing.onnx", "cpu")
    with pytest.raises(CheckpointError, match="is a file"):
        load_network(shipped_checkpoint() / "config.json", "cpu")


def test_open_loop_evaluation_reads_the_same_figures_through_the_export(exported, tiny_dataset):
    from cogad.evaluation.open_loop.evaluator import evaluate

    folder, path = exported
    results = [evaluate(network, tiny_dataset, "test", max_samples=8, progress=False)
               for network in (load_network(folder, "cpu"), load_network(path, "cpu"))]
    for a, b in zip(*(r["planners"]["cogad"]["stp3"]["l2_m"].values() for r in results)):
        assert a == pytest.approx(b, abs=1e-3)
    assert results[0]["intent"] == results[1]["intent"]
