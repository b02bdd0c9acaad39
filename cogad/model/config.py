"""The network's configuration: one frozen dataclass, the `paper` and `small` presets, flat JSON I/O."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from cogad.sim.raster import BevSpec


class ConfigError(ValueError):
    """A configuration value or file is wrong; the message names it and the fix."""


@dataclass(frozen=True)
class ModelConfig:
    """Sizes and ablation switches of the CogAD network.

    The raster geometry (raster_channels, raster_hw, bev_range_m) must match the dataset's BevSpec;
    the bev_h x bev_w grid is where the BEV features live (the paper's 100 x 100 over 60 x 30 m).
    Ablation switches follow the paper's tables; every one defaults to the full model.
    """

    dim: int = 256
    heads: int = 8
    bev_h: int = 100
    bev_w: int = 100
    bev_stages: int = 2
    raster_channels: int = 11
    raster_hw: tuple[int, int] = (100, 100)
    bev_range_m: tuple[float, float] = (30.0, 15.0)  # half extents x, y of the BEV [m]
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
    # not in the paper, which feeds no ego state: an option to measure what the speed adds
    ego_speed_input: bool = False

    @property
    def modes(self) -> int:
        """Trajectory modes per intent (1 in the 'no trajectory uncertainty' ablation)."""
        return self.num_modes if self.trajectory_uncertainty else 1

    @property
    def intents(self) -> int:
        return self.num_intents if self.intent_uncertainty else 1

    def validate(self) -> None:
        positive = ("dim", "heads", "bev_h", "bev_w", "raster_channels", "det_layers", "map_layers", "ego_layers",
                    "agent_queries", "agent_classes", "map_elements", "map_points", "map_classes", "num_intents",
                    "num_modes", "future_steps")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"ModelConfig.{name} must be a positive integer, got {value!r}")
        if self.dim % self.heads or self.dim % 8:
            raise ConfigError(f"ModelConfig.dim ({self.dim}) must be a multiple of heads ({self.heads}) and of 8")
        if self.map_points < 2:
            raise ConfigError(f"ModelConfig.map_points must be >= 2 (a polyline), got {self.map_points}")
        if len(self.raster_hw) != 2 or len(self.bev_range_m) != 2:
            raise ConfigError("ModelConfig.raster_hw and bev_range_m take two values each")

    def check_against(self, spec: BevSpec) -> None:
        """Raise ConfigError when the dataset's raster is not what this network reads."""
        expected = (spec.num_channels, (spec.height, spec.width), (spec.x_range[1], spec.y_range[1]))
        actual = (self.raster_channels, tuple(self.raster_hw), tuple(self.bev_range_m))
        if expected != actual:
            raise ConfigError(f"the dataset's raster (channels, (H, W), half range) is {expected} but the model "
                              f"expects {actual}; use a dataset made with the same BevSpec or a matching config")

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, values: dict) -> "ModelConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"unknown ModelConfig keys {unknown}; valid keys: {sorted(known)}")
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
    """Sized to train on 2 CPU cores in about an hour and run under 30 ms: 64-d, 25 x 25 BEV, one
    decoder layer per transformer, 16 agent queries (our scenes show at most 7 agents in view) and
    40 x 10 map queries (at most 38 elements in view). Intents and modes stay the paper's 30 x 6."""
    values = dict(dim=64, heads=4, bev_h=25, bev_w=25, bev_stages=1, det_layers=1, map_layers=1, ego_layers=1,
                  agent_queries=16, map_elements=40, map_points=10)
    values.update(overrides)
    return paper_config(**values)


PRESETS = {"paper": paper_config, "small": small_config}


def preset(name: str, **overrides) -> ModelConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name](**overrides)
