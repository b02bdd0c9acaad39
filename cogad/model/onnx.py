"""The network as an ONNX graph, for deployment: the export through torch.onnx's dynamo-based
exporter, and an onnxruntime session that answers with the same PlanOutput as the torch module.

One .onnx file carries everything a runtime needs: the graph, its weights, and in its metadata the
network's config (the BEV it reads, whether it takes the ego motion and the route points), the
sha256 of the checkpoint weights it was exported from and the names of its outputs.

Inputs (the batch dimension is dynamic):
    raster       (B, C, H, W) float32 in [0, 1], the BEV raster
    command      (B,) int64, the navigation Command
    ego_motion   (B, 3) float32 [m/s, m/s^2, rad/s], only for a network trained with ego_motion_input
    route_points (B, K, 2) float32 [m] ego frame, only for a network trained with route_points_input
Outputs: OUTPUT_NAMES, the PlanOutput fields in that order (shapes and units as PlanOutput gives).
"""
from __future__ import annotations

import contextlib
import json
import logging
import os
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from cogad.model.checkpoint import WEIGHTS, CheckpointError, load_model, weights_digest
from cogad.model.config import ConfigError, ModelConfig
from cogad.model.network import CogAD, PlanOutput
from cogad.perception.detection import Detections
from cogad.perception.mapping import MapElements
from cogad.sim.commands import ROUTE_POINT_DISTANCES_M

OUTPUT_NAMES = ("intent_logits", "anchors", "trajectories", "mode_logits", "det_logits", "det_boxes", "det_heading",
                "det_speed", "det_features", "forecasts", "forecast_logits", "map_logits", "map_points",
                "map_features")
SCHEMA = "cogad.onnx/1"
# torch.export specialises a dimension whose example size is 1, so the batch is traced at 2
EXAMPLE_BATCH = 2
MAX_BATCH = 4096
# how close onnxruntime must stay to torch: |difference| <= TOLERANCE * scale, where an output's scale
# is max(1, its largest |value|). Coordinates reach 100 m, and float32 sums of such terms differ by
# ~1e-6 of that between kernels even where the value itself is near 0.
TOLERANCE = 1e-4


def output_scale(reference: torch.Tensor) -> float:
    return max(1.0, float(reference.abs().max())) if reference.numel() else 1.0


def flatten_output(out: PlanOutput) -> tuple[torch.Tensor, ...]:
    """The PlanOutput as tensors in the order of OUTPUT_NAMES."""
    d, m = out.detections, out.map
    return (out.intent_logits, out.anchors, out.trajectories, out.mode_logits, d.logits, d.boxes, d.heading, d.speed,
            d.features, out.forecasts, out.forecast_logits, m.logits, m.points, m.features)


def unflatten_output(tensors) -> PlanOutput:
    """Tensors in the order of OUTPUT_NAMES -> PlanOutput."""
    t = list(tensors)
    if len(t) != len(OUTPUT_NAMES):
        raise ValueError(f"expected {len(OUTPUT_NAMES)} outputs ({', '.join(OUTPUT_NAMES)}), got {len(t)}")
    return PlanOutput(t[0], t[1], t[2], t[3], Detections(*t[4:9]), t[9], t[10], MapElements(*t[11:14]))


class _ExportGraph(nn.Module):
    """CogAD with flat tensor inputs and outputs, the shape an ONNX graph has."""

    def __init__(self, model: CogAD):
        super().__init__()
        self.model = model

    def forward(self, raster: torch.Tensor, command: torch.Tensor, first: torch.Tensor | None = None,
                second: torch.Tensor | None = None):
        # the optional inputs the config asks for, in input_names' order
        named = dict(zip(input_names(self.model.config)[2:], (first, second)))
        return flatten_output(self.model(raster, command, named.get("ego_motion"), named.get("route_points")))


def input_names(config: ModelConfig) -> tuple[str, ...]:
    return (("raster", "command") + (("ego_motion",) if config.ego_motion_input else ())
            + (("route_points",) if config.route_points_input else ()))


def example_inputs(config: ModelConfig, batch: int = EXAMPLE_BATCH, seed: int = 0) -> tuple[torch.Tensor | None, ...]:
    """Well-formed random inputs in the network's own argument order (raster, command, ego motion,
    route points; None for an input the config does not read): a sparse binary raster, random
    commands, highway-like ego motion, route points along gentle bends."""
    gen = torch.Generator().manual_seed(seed)
    raster = (torch.rand(batch, config.raster_channels, *config.raster_hw, generator=gen) > 0.9).float()
    command = torch.randint(0, 3, (batch,), generator=gen)
    motion = route = None
    if config.ego_motion_input:
        motion = torch.stack([torch.rand(batch, generator=gen) * 30, torch.randn(batch, generator=gen),
                              torch.randn(batch, generator=gen) * 0.1], -1)
    if config.route_points_input:
        distances = torch.tensor(ROUTE_POINT_DISTANCES_M)
        bend = 0.01 * torch.randn(batch, 1, generator=gen)
        route = torch.stack([distances.repeat(batch, 1), bend * distances ** 2], -1)
    return raster, command, motion, route


def export_onnx(checkpoint: str | Path, out: str | Path) -> Path:
    """Exports a checkpoint's network to `out` (written whole or not at all) and returns the path."""
    model, _ = load_model(checkpoint)
    return export_model(model, out, weights_sha256=weights_digest(Path(checkpoint) / WEIGHTS),
                        source=Path(checkpoint).name)


def export_model(model: CogAD, out: str | Path, weights_sha256: str = "", source: str = "") -> Path:
    """Exports a CogAD module (on the CPU) to `out`, recording its config, the sha256 of the weights it
    came from and their name in the graph's metadata."""
    import onnx

    config = model.config
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    names = input_names(config)
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    tmp = out.with_name(out.name + ".tmp")
    with torch.no_grad(), _quiet_exporter():
        # the graph takes only the inputs the config reads, in input_names' order
        graph_inputs = tuple(x for x in example_inputs(config) if x is not None)
        torch.onnx.export(_ExportGraph(model).eval(), graph_inputs, str(tmp), dynamo=True,
                          input_names=list(names), output_names=list(OUTPUT_NAMES),
                          dynamic_shapes=tuple({0: batch} for _ in names), optimize=True, verbose=False,
                          external_data=False)
    graph = onnx.load(str(tmp))
    meta = {"cogad.schema": SCHEMA, "cogad.config": json.dumps(config.to_json()),
            "cogad.weights_sha256": weights_sha256, "cogad.checkpoint": source, "cogad.outputs": ",".join(OUTPUT_NAMES)}
    del graph.metadata_props[:]
    for key, value in meta.items():
        graph.metadata_props.add(key=key, value=value)
    onnx.save(graph, str(tmp))
    os.replace(tmp, out)
    return out


@contextlib.contextmanager
def _quiet_exporter():
    """The exporter's own chatter (its optimiser's notes on every op it does not fold, deprecation
    warnings of its internals) is not the user's concern; errors still surface."""
    loggers = [logging.getLogger(name) for name in ("onnxscript", "onnx_ir", "torch.onnx")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            warnings.filterwarnings("ignore", message=".*axis name.*", category=UserWarning)
            yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


def providers(device: str) -> list[str]:
    """onnxruntime's execution providers for a device: CUDA first where asked for and available."""
    import onnxruntime as ort

    if device.startswith("cuda"):
        if "CUDAExecutionProvider" not in ort.get_available_providers():
            raise ConfigError(f"device {device!r}: this onnxruntime has no CUDA provider (available: "
                              f"{', '.join(ort.get_available_providers())}); install onnxruntime-gpu or use --device cpu")
        return ["CUDAExecutionProvider", "CPUExecutionProvider"]
    return ["CPUExecutionProvider"]


class OnnxNetwork:
    """An exported network run by onnxruntime. Called as the torch module is, it returns a
    PlanOutput of torch tensors (on the CPU), so the stack cannot tell the two apart."""

    def __init__(self, path: str | Path, device: str = "cpu", threads: int | None = None):
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise CheckpointError(f"{self.path}: no such ONNX file; write one with `cogad export onnx --out {self.path}`")
        options = ort.SessionOptions()
        if threads:
            options.intra_op_num_threads = threads
        options.log_severity_level = 3  # warnings about unused initialisers are not the user's concern
        # the threads sleep between runs instead of spinning: in the stack the safety layer runs right
        # after each forward on the same cores, and spinning threads took them from it (the input
        # conversion's p99 in `cogad bench stack` 41-47 ms with spinning, against 16-25 ms in torch)
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(self.path), options, providers=providers(device))
        except Exception as exc:  # onnxruntime raises its own types for unreadable graphs
            raise CheckpointError(f"{self.path} is not an ONNX graph onnxruntime can run ({exc})") from None
        meta = self.session.get_modelmeta().custom_metadata_map
        if meta.get("cogad.schema") != SCHEMA:
            raise CheckpointError(f"{self.path} was not written by `cogad export onnx` (no {SCHEMA} metadata); "
                                  "export the checkpoint again")
        self.config = ModelConfig.from_json(json.loads(meta["cogad.config"]))
        self.weights_sha256 = meta["cogad.weights_sha256"]
        self.inputs = input_names(self.config)
        outputs = tuple(o.name for o in self.session.get_outputs())
        if outputs != OUTPUT_NAMES:
            raise CheckpointError(f"{self.path}: outputs {outputs} are not {OUTPUT_NAMES}; export it again")

    def __call__(self, raster: torch.Tensor, command: torch.Tensor, ego_motion: torch.Tensor | None = None,
                 route_points: torch.Tensor | None = None) -> PlanOutput:
        if (ego_motion is not None) != self.config.ego_motion_input:
            raise ValueError("this network reads the ego motion: pass ego_motion (B, 3)" if self.config.ego_motion_input
                             else "this network is the paper's setting and reads no ego state; pass ego_motion=None")
        if (route_points is not None) != self.config.route_points_input:
            raise ValueError("this network reads the route points: pass route_points (B, K, 2)" if self.config.route_points_input
                             else "this network reads the command alone, as the paper's; pass route_points=None")
        values = [np.ascontiguousarray(raster, np.float32), np.ascontiguousarray(command, np.int64)]
        for optional in (ego_motion, route_points):
            if optional is not None:
                values.append(np.ascontiguousarray(optional, np.float32))
        outputs = self.session.run(None, dict(zip(self.inputs, values)))
        return unflatten_output(torch.from_numpy(o) for o in outputs)


def largest_deviation(network: OnnxNetwork, model: CogAD, inputs: tuple[torch.Tensor, ...]) -> tuple[str, float]:
    """(output name, value) of the largest |onnxruntime - torch| / (TOLERANCE * scale): at most 1
    means the export is faithful within the tolerance."""
    with torch.no_grad():
        reference = flatten_output(model(*inputs))
    got = flatten_output(network(*inputs))
    ratios = [float((g - r).abs().max()) / (TOLERANCE * output_scale(r)) for g, r in zip(got, reference)]
    worst = int(np.argmax(ratios))
    return OUTPUT_NAMES[worst], ratios[worst]
