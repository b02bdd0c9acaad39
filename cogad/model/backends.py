"""The ways to run the network: the torch module from a checkpoint folder, on the CPU or CUDA, or its
ONNX export (`cogad export onnx`) through onnxruntime. Whatever runs it answers to `Network`, so
the stack, the closed loop and the benchmarks take either.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Protocol

import torch

from cogad.model.checkpoint import WEIGHTS, CheckpointError, load_model, weights_digest
from cogad.model.config import ConfigError, ModelConfig
from cogad.model.network import PlanOutput

DEVICE_CHOICES = "auto, cpu, cuda or cuda:N"


class Network(Protocol):
    """raster (B, C, H, W) float [0, 1], command (B,) long, ego_motion (B, 3) or None, route_points
    (B, K, 2) or None -> PlanOutput."""

    config: ModelConfig

    def __call__(self, raster: torch.Tensor, command: torch.Tensor, ego_motion: torch.Tensor | None = None,
                 route_points: torch.Tensor | None = None) -> PlanOutput: ...


def resolve_device(name: str = "auto") -> torch.device:
    """'auto' is CUDA where there is one, else the CPU; 'cpu', 'cuda' and 'cuda:N' are taken as
    named, once checked against what this machine has."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if not re.fullmatch(r"cpu|cuda(:\d+)?", name):
        raise ConfigError(f"device {name!r} is not one of {DEVICE_CHOICES}")
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"device {name!r}: this machine (or this torch build) has no CUDA; use --device cpu")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ConfigError(f"device {name!r}: there are only {torch.cuda.device_count()} CUDA devices")
    return device


def is_onnx(source: str | Path) -> bool:
    return Path(source).suffix == ".onnx"


def load_network(source: str | Path, device: str = "auto") -> Network:
    """A checkpoint folder -> the CogAD module on the device, in eval mode; an .onnx file (from
    `cogad export onnx`) -> an OnnxNetwork with the device's onnxruntime provider."""
    dev = resolve_device(device)
    if is_onnx(source):
        from cogad.model.onnx import OnnxNetwork

        return OnnxNetwork(source, device=dev.type, threads=torch.get_num_threads())
    if Path(source).is_file():
        raise CheckpointError(f"{source} is a file: a checkpoint is a folder (with {WEIGHTS} and config.json), or "
                              "an .onnx file written by `cogad export onnx`")
    model, _ = load_model(source, dev)
    return model


def network_digest(source: str | Path) -> str:
    """sha256 of what runs: a checkpoint's weights file, or the whole .onnx file (a graph computes
    within float tolerance of its weights, not bit for bit, so it is a network of its own)."""
    path = Path(source) if is_onnx(source) else Path(source) / WEIGHTS
    return weights_digest(path) if path.is_file() else ""


def network_device(network: Network) -> torch.device:
    """Where a network's inputs must be: its parameters' device, the CPU for onnxruntime (which
    takes numpy arrays and moves them itself)."""
    if isinstance(network, torch.nn.Module):
        return next(network.parameters()).device
    return torch.device("cpu")
