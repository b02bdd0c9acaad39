"""The ego-motion option: CAN-bus signals projected into the BEV, as the public BEVFormer does.

BEVFormer passes the ego's CAN-bus vector through a small MLP (`can_bus_mlp`) and adds the result
to every BEV query. Here the signals are what a car's CAN bus reports and what the closed loop
measures: speed [m/s], longitudinal acceleration [m/s^2] and yaw rate [rad/s]. The paper feeds no
ego state at all; this is an option beside that setting, not a replacement for it.
"""
from __future__ import annotations

import torch
from torch import nn

EGO_MOTION_SIGNALS = ("speed", "acceleration", "yaw_rate")
# typical magnitudes of the signals on our roads, so that the MLP sees O(1) inputs
EGO_MOTION_SCALE = (10.0, 2.0, 0.2)


class EgoMotionEncoder(nn.Module):
    """(B, 3) [speed m/s, acceleration m/s^2, yaw rate rad/s] -> (B, dim) added to every BEV cell."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("scale", torch.tensor(EGO_MOTION_SCALE, dtype=torch.float32))
        self.mlp = nn.Sequential(nn.Linear(len(EGO_MOTION_SIGNALS), dim // 2), nn.ReLU(inplace=True),
                                 nn.Linear(dim // 2, dim), nn.ReLU(inplace=True))

    def forward(self, bev: torch.Tensor, motion: torch.Tensor) -> torch.Tensor:
        """bev (B, D, H, W) + the embedding of motion (B, 3), broadcast over the cells."""
        if motion.ndim != 2 or motion.shape[1] != len(EGO_MOTION_SIGNALS):
            raise ValueError(f"ego motion must be (B, {len(EGO_MOTION_SIGNALS)}) {EGO_MOTION_SIGNALS}, "
                             f"got {tuple(motion.shape)}")
        # a value-dependent check has no place in a traced graph (ONNX export); eager calls keep it
        if not torch.compiler.is_compiling() and not torch.isfinite(motion).all():
            raise ValueError("ego motion holds non-finite values")
        return bev + self.mlp(motion.to(bev.dtype) / self.scale)[:, :, None, None]
