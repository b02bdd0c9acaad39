"""Network speed on this machine: forward latency at batch 1 (median, p99) of the `small` and `paper`
presets, their parameter counts, and training throughput (samples per second of forward, losses,
backward and optimiser step) on random well-formed batches. The two variants the stack ships are
also exported to ONNX and timed in onnxruntime in the same run, beside torch."""
from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from cogad.model.config import preset
from cogad.sim.commands import ROUTE_POINT_DISTANCES_M
from cogad.sim.raster import bev_preset
from cogad.dataset.loader import DrivingBatch
from cogad.model.losses import compute_losses
from cogad.model.backends import Network, network_device, resolve_device
from cogad.model.network import CogAD, network_inputs
from cogad.model.onnx import OnnxNetwork, export_model
from cogad.training.trainer import TrainConfig, _param_groups


def _batch(config, batch: int, seed: int = 0) -> DrivingBatch:
    gen = torch.Generator().manual_seed(seed)
    t = config.future_steps
    steps = torch.arange(1, t + 1) * 0.5
    future = torch.zeros(batch, t, 3)
    future[..., 0] = 20.0 * steps
    agents = torch.zeros(batch, 8, 7)
    agents[..., :2] = (torch.rand(batch, 8, 2, generator=gen) - 0.5) * 40
    agents[..., 3:5] = torch.tensor([5.0, 2.0])
    agent_future = agents[:, :, None, :3].repeat(1, 1, t, 1)
    map_points = (torch.rand(batch, 20, 20, 2, generator=gen) - 0.5) * 40
    straight_ahead = torch.tensor([[d, 0.0] for d in ROUTE_POINT_DISTANCES_M])
    return DrivingBatch(
        raster=(torch.rand(batch, config.raster_channels, *config.raster_hw, generator=gen) > 0.9).float(),
        command=torch.full((batch,), 2, dtype=torch.long), route_points=straight_ahead.repeat(batch, 1, 1),
        ego_future=future, ego_future_mask=torch.ones(batch, t, dtype=torch.bool),
        ego_state=torch.tensor([[20.0, 0.0, 0.0]]).repeat(batch, 1), agents=agents,
        agents_mask=torch.ones(batch, 8, dtype=torch.bool), agents_nearby_mask=torch.ones(batch, 8, dtype=torch.bool),
        agent_future=agent_future, agent_future_mask=torch.ones(batch, 8, t, dtype=torch.bool), map_points=map_points,
        map_classes=torch.zeros(batch, 20, dtype=torch.long), map_mask=torch.ones(batch, 20, dtype=torch.bool),
        scene=torch.zeros(batch, dtype=torch.long), seed=torch.zeros(batch, dtype=torch.long), time_s=torch.zeros(batch))


def _latency(network: Network, repeats: int) -> dict:
    """Forward at batch 1, on the network's device, with the output back on the CPU (where the
    safety layer reads it), as the stack calls it."""
    device = network_device(network)
    batch = _batch(network.config, 1).to(device)
    inputs = network_inputs(network.config, batch)
    with torch.inference_mode():
        for _ in range(3):
            network(*inputs).to("cpu")
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            network(*inputs).to("cpu")
            times.append(time.perf_counter() - start)
    a = np.asarray(times) * 1e3
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)), "n": repeats}


def _onnx_latency(model: CogAD, repeats: int, device: torch.device) -> dict:
    """The same network exported (cogad.model.onnx) and run by onnxruntime."""
    with tempfile.TemporaryDirectory() as folder:
        path = export_model(model, Path(folder) / "network.onnx")
        return _latency(OnnxNetwork(path, device=device.type, threads=torch.get_num_threads()), repeats)


def _train_rate(model: CogAD, batch_size: int, steps: int) -> float:
    model.train()
    batch = _batch(model.config, batch_size).to(network_device(model))
    opt = torch.optim.AdamW(_param_groups(model, TrainConfig()))
    for k in range(steps + 1):
        if k == 1:
            start = time.perf_counter()
        terms = compute_losses(model, model.run(batch), batch)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
    return steps * batch_size / (time.perf_counter() - start)


def _variants(repeats: int):
    """(name, config, latency repeats, training batch, also through onnxruntime): the presets on the
    default BEV, the ego-motion option, and the small preset on the paper's BEV (what the larger
    raster costs). The two networks the stack ships are also timed as ONNX exports."""
    paper_bev = bev_preset("paper")
    return (("small", preset("small"), repeats, 32, True),
            ("small + ego motion", preset("small", ego_motion_input=True), repeats, 32, True),
            ("small, paper BEV", preset("small").for_bev(paper_bev), repeats, 32, False),
            ("paper", preset("paper"), max(repeats // 10, 5), 2, False))


def run(repeats: int = 100, train_steps: int = 5, markdown: str | None = None, device: str = "auto") -> dict:
    """Every variant's forward latency in torch (and, for the shipped presets, in onnxruntime, in the
    same run) and its training throughput, on `device`."""
    import onnxruntime

    torch.manual_seed(0)
    dev = resolve_device(device)
    figures = {}
    for name, config, latency_repeats, train_batch, onnx in _variants(repeats):
        model = CogAD(config).eval()
        figures[name] = {"parameters": model.num_parameters()}
        if onnx:  # exported from the CPU copy, before the module moves to the device
            figures[name]["onnxruntime_latency"] = _onnx_latency(model, latency_repeats, dev)
        model.to(dev)
        figures[name].update(latency=_latency(model, latency_repeats), train_batch=train_batch,
                             train_samples_per_s=_train_rate(model, train_batch, train_steps))
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, device {dev}, torch " \
              f"{torch.__version__} ({torch.get_num_threads()} threads), onnxruntime {onnxruntime.__version__}, " \
              f"Python {platform.python_version()}"
    lines = [f"machine: {machine}", "",
             "| preset | parameters | torch forward batch 1 median | p99 | onnxruntime median | p99 | "
             "onnxruntime / torch (median) | training samples/s (batch) |",
             "|---|---|---|---|---|---|---|---|"]
    for name, f in figures.items():
        torch_ms, ort = f["latency"], f.get("onnxruntime_latency")
        ort_cells = (f"{ort['median_ms']:.1f} ms | {ort['p99_ms']:.1f} ms | {ort['median_ms'] / torch_ms['median_ms']:.2f}x"
                     if ort else "- | - | -")
        lines.append(f"| {name} | {f['parameters']:,} | {torch_ms['median_ms']:.1f} ms | {torch_ms['p99_ms']:.1f} ms | "
                     f"{ort_cells} | {f['train_samples_per_s']:.1f} ({f['train_batch']}) |")
    lines.append(f"\ntarget: small forward < 30 ms -> {'met' if figures['small']['latency']['median_ms'] < 30 else 'missed'}")
    text = "\n".join(lines)
    print(text)
    if markdown:
        with open(markdown, "w") as fh:
            fh.write(text + "\n")
    return figures
