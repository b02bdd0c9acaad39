"""The network's configuration: one frozen dataclass, the `paper` and `small` presets, flat JSON I/O."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from cogad.sim.raster import STATIC_CHANNELS, BevSpec

_DEFAULT_BEV = BevSpec()


class ConfigError(ValueError):
    """A configuration value or file is wrong; the message names it and the fix."""


@dataclass(frozen=True)
class ModelConfig:
    """Sizes and ablation switches of the CogAD network.

    The raster geometry (raster_channels, raster_hw, bev_x_range, bev_y_range) must match the
    dataset's BevSpec (`for_bev` copies it); the bev_h x bev_w grid is where the BEV features live
    (the paper's 100 x 100 over 60 x 30 m). Ablation switches follow the paper's tables; every one
    defaults to the full model, and tests/model/test_ablations.py holds each to its meaning.
    plan_topk: the trajectory loss also regresses the modes of the k most likely predicted intents
    (besides the ground-truth one), so that the plan of whichever intent wins at inference is trained.
    """

    dim: int = 256
    heads: int = 8
    bev_h: int = 100
    bev_w: int = 100
    bev_stages: int = 2
    raster_channels: int = 11
    raster_hw: tuple[int, int] = (_DEFAULT_BEV.height, _DEFAULT_BEV.width)
    bev_x_range: tuple[float, float] = _DEFAULT_BEV.x_range  # [m] ego frame, forward
    bev_y_range: tuple[float, float] = _DEFAULT_BEV.y_range  # [m] ego frame, left
    det_layers: int = 3
    map_layers: int = 3
    ego_layers: int = 3
    agent_queries: int = 300
    agent_classes: int = 2
    map_elements: int = 100
    map_points: int = 20
    map_classes: int = 3
    num_intents: int = 30
    num_modes: int = 6
    future_steps: int = 6
    # ablations (paper, Tables 3-5)
    bev_interaction: bool = True
    instance_interaction: bool = True
    intent_uncertainty: bool = True
    trajectory_uncertainty: bool = True
    bev_adapter: bool = True
    mode_sharing: bool = True
    bidirectional: bool = True
    plan_topk: int = 3
    # not in the paper, which feeds no ego state: BEVFormer's CAN-bus input (speed, acceleration,
    # yaw rate added to the BEV), an option beside the paper's setting
    ego_motion_input: bool = False
    # not in the paper, which gives the ego queries the command alone: the route's lane centre at
    # fixed distances ahead (cogad.sim.commands.ROUTE_POINT_DISTANCES_M; the target points of
    # TransFuser and TCP), added to every ego query beside E_cmd. It tells a right turn at a
    # roundabout's entry (into the ring) from the first exit, which the command alone does not.
    route_points_input: bool = False
    # not in the paper, whose plans are ego-frame waypoints: the anchors and the trajectory modes as
    # (distance along the route, offset to its left) on the route points' polyline, mapped into the
    # ego frame (cogad.trajectory_planner.route_frame), so that a plan that keeps to the route
    # follows its bends. Needs route_points_input.
    route_frame_plans: bool = False
    # not in the paper: each anchor's offset from the ego's extrapolated motion (its CAN-bus speed,
    # acceleration and yaw rate kept for 3 s), added to that anchor's ego query (E_fit), so that the
    # intent head can tell apart anchors that differ in speed alone. Needs ego_motion_input.
    anchor_motion_fit: bool = False

    @property
    def modes(self) -> int:
        """The ego's trajectory modes per intent (1 in the 'no trajectory uncertainty' ablation, which
        is about planning: motion forecasting keeps its num_modes modes)."""
        return self.num_modes if self.trajectory_uncertainty else 1

    @property
    def intents(self) -> int:
        return self.num_intents if self.intent_uncertainty else 1

    def validate(self) -> None:
        positive = ("dim", "heads", "bev_h", "bev_w", "raster_channels", "det_layers", "map_layers", "ego_layers",
                    "agent_queries", "agent_classes", "map_elements", "map_points", "map_classes", "num_intents",
                    "num_modes", "future_steps", "plan_topk")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"ModelConfig.{name} must be a positive integer, got {value!r}")
        if self.dim % self.heads or self.dim % 8:
            raise ConfigError(f"ModelConfig.dim ({self.dim}) must be a multiple of heads ({self.heads}) and of 8")
        if self.map_points < 2:
            raise ConfigError(f"ModelConfig.map_points must be >= 2 (a polyline), got {self.map_points}")
        if len(self.raster_hw) != 2 or len(self.bev_x_range) != 2 or len(self.bev_y_range) != 2:
            raise ConfigError("ModelConfig.raster_hw, bev_x_range and bev_y_range take two values each")
        if self.route_frame_plans and not self.route_points_input:
            raise ConfigError("ModelConfig.route_frame_plans plans along the route points: set route_points_input too "
                              "(cogad train --route-points --route-frame)")
        if self.anchor_motion_fit and not self.ego_motion_input:
            raise ConfigError("ModelConfig.anchor_motion_fit compares the anchors with the ego motion: set "
                              "ego_motion_input too (cogad train --ego-motion --motion-fit)")
        if not (self.bev_x_range[0] < 0 < self.bev_x_range[1] and self.bev_y_range[0] < 0 < self.bev_y_range[1]):
            raise ConfigError(f"ModelConfig: the BEV must contain the ego, got x {self.bev_x_range}, y {self.bev_y_range}")

    def for_bev(self, spec: BevSpec) -> "ModelConfig":
        """This config reading rasters of the given geometry."""
        return replace(self, raster_channels=spec.num_channels, raster_hw=(spec.height, spec.width),
                       bev_x_range=tuple(spec.x_range), bev_y_range=tuple(spec.y_range))

    def bev_spec(self) -> BevSpec:
        """The raster geometry this network reads. The history frames are 0.1 s apart, newest at t0
        (the data engine's BevSpec default); their count follows from the channels."""
        frames = (self.raster_channels - len(STATIC_CHANNELS)) // 2
        history = tuple(round(0.1 * k, 1) for k in reversed(range(frames)))
        spec = BevSpec(x_range=tuple(self.bev_x_range), y_range=tuple(self.bev_y_range), height=self.raster_hw[0],
                       width=self.raster_hw[1], history_s=history)
        self.check_against(spec)
        return spec

    def check_against(self, spec: BevSpec) -> None:
        """Raise ConfigError when the dataset's raster is not what this network reads."""
        expected = (spec.num_channels, (spec.height, spec.width), tuple(spec.x_range), tuple(spec.y_range))
        actual = (self.raster_channels, tuple(self.raster_hw), tuple(self.bev_x_range), tuple(self.bev_y_range))
        if expected != actual:
            raise ConfigError(f"the dataset's raster (channels, (H, W), x range, y range) is {expected} but the model "
                              f"expects {actual}; use a dataset made with the same BEV (cogad data generate --bev) "
                              f"or a checkpoint trained on it")

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, values: dict) -> "ModelConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"unknown ModelConfig keys {unknown}; valid keys: {sorted(known)} (a checkpoint "
                              f"from an older version of this project must be retrained)")
        cleaned = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        config = cls(**cleaned)
        config.validate()
        return config

    @classmethod
    def load(cls, path: str | Path) -> "ModelConfig":
        path = Path(path)
        try:
            values = json.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"model config {path} does not exist") from None
        except json.JSONDecodeError as exc:
            raise ConfigError(f"model config {path} is not valid JSON ({exc})") from None
        if not isinstance(values, dict):
            raise ConfigError(f"model config {path} must hold a JSON object of ModelConfig fields")
        return cls.from_json(values)


def paper_config(**overrides) -> ModelConfig:
    """The paper's sizes: 256-d, 100 x 100 BEV, 300 agent queries, 100 x 20 map queries, 30 x 6."""
    config = replace(ModelConfig(), **overrides)
    config.validate()
    return config


def small_config(**overrides) -> ModelConfig:
    """Sized to train on 2 CPU cores in about two hours and run under 30 ms: 64-d, a 30 x 20 BEV grid
    (about 4 m x 2.4 m cells over the default raster), one decoder layer per transformer, 16 agent
    queries and 40 x 10 map queries. Intents and modes stay the paper's 30 x 6."""
    values = dict(dim=64, heads=4, bev_h=30, bev_w=20, bev_stages=1, det_layers=1, map_layers=1, ego_layers=1,
                  agent_queries=16, map_elements=40, map_points=10)
    values.update(overrides)
    return paper_config(**values)


PRESETS = {"paper": paper_config, "small": small_config}


def preset(name: str, **overrides) -> ModelConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name](**overrides)
