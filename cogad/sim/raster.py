"""The BEV renderer: one piece of code for the data engine and the closed-loop harness.

It draws what a top-down sensor would record. Static layers (drivable area, road boundaries,
centrelines) are drawn in the ego frame of the current time. Each history frame (painted divider
dashes and agent boxes) is drawn in the ego frame of *its own* time, without ego-motion compensation,
as a sensor mounted on the car sees it: the dashes sliding backwards between frames is what lets the
network perceive its own speed without an ego-state input, and the boxes' displacement shows the
other agents' relative motion.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from cogad.safety.geometry import box_corners
from cogad.safety.types import BoxColumn
from cogad.sim.frames import world_to_ego
from cogad.sim.road_map import MapClass, RoadMap

STATIC_CHANNELS = ("drivable", "boundary", "centreline")
# Lines and dashes are sampled every ~1 m; this margin keeps their segments that cross the edge.
SAMPLE_MARGIN_M = 2.0


@dataclass(frozen=True)
class BevSpec:
    """Raster geometry, ego frame: x forward in x_range [m], y left in y_range [m].

    The raster is (C, height, width): row 0 is the front edge (x = x_max), column 0 the left edge
    (y = y_max), so an image viewer shows it with forward up and left to the left.
    history_s: past times [s] of the sensor frames, oldest first, each a multiple of 0.1 s.

    The default is sized for highway-env's roads: 100 m ahead covers the 3 s future at 30 m/s (90 m)
    and an own-lane leader at IDM's desired gap (41-55 m at 20-30 m/s); 20 m behind shows the
    closing traffic; 24 m to each side holds a junction turn's 3 s path. 0.8 m x 0.5 m pixels keep the
    raster at 14 400 pixels, 1.44 times the paper's 100 x 100. `BEV_PRESETS["paper"]` is the paper's
    60 m x 30 m centred on the ego.
    """

    x_range: tuple[float, float] = (-20.0, 100.0)
    y_range: tuple[float, float] = (-24.0, 24.0)
    height: int = 150
    width: int = 96
    history_s: tuple[float, ...] = (0.3, 0.2, 0.1, 0.0)

    @classmethod
    def from_json(cls, values: dict) -> "BevSpec":
        """The spec stored in a manifest (lists for tuples; absent keys take the defaults)."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

    def validate(self) -> None:
        if not (self.x_range[0] < self.x_range[1] and self.y_range[0] < self.y_range[1]):
            raise ValueError(f"BevSpec: ranges must be increasing, got x {self.x_range}, y {self.y_range}")
        if self.height < 8 or self.width < 8:
            raise ValueError(f"BevSpec: raster must be at least 8x8, got {self.height}x{self.width}")
        if (self.height * self.width) % 8:
            raise ValueError("BevSpec: height*width must be a multiple of 8 (rasters are bit-packed)")
        if not self.history_s or any(h < 0 for h in self.history_s) or list(self.history_s) != sorted(self.history_s, reverse=True):
            raise ValueError(f"BevSpec: history_s must be non-negative and oldest first, got {self.history_s}")
        if any(abs(h * 10 - round(h * 10)) > 1e-6 for h in self.history_s):
            raise ValueError(f"BevSpec: history_s must be multiples of 0.1 s, got {self.history_s}")

    @property
    def channel_names(self) -> tuple[str, ...]:
        names = list(STATIC_CHANNELS)
        for h in self.history_s:
            names += [f"dashes_t-{h:.1f}", f"agents_t-{h:.1f}"]
        return tuple(names)

    @property
    def num_channels(self) -> int:
        return len(STATIC_CHANNELS) + 2 * len(self.history_s)

    @property
    def resolution(self) -> tuple[float, float]:
        """Pixel size [m] along x (rows) and y (columns)."""
        return ((self.x_range[1] - self.x_range[0]) / self.height, (self.y_range[1] - self.y_range[0]) / self.width)

    @property
    def radius(self) -> float:
        """Distance [m] from the ego beyond which nothing can reach the raster."""
        return float(np.hypot(max(map(abs, self.x_range)), max(map(abs, self.y_range))))

    def to_pixels(self, xy_ego: np.ndarray) -> np.ndarray:
        """Ego-frame points (..., 2) [m] -> the PIL coordinates (..., 2) (column, row) the renderer
        draws at. PIL's pixel (c, r) spans [c, c + 1) x [r, r + 1), so a pixel shows what lies half a
        pixel behind and to the right of the centre these coordinates meant to give it (0.4 m and
        0.25 m at the default resolution): kept, since every dataset and checkpoint was made with it,
        and pixel_centres says where each drawn pixel's centre truly is."""
        rx, ry = self.resolution
        col = (self.y_range[1] - xy_ego[..., 1]) / ry - 0.5
        row = (self.x_range[1] - xy_ego[..., 0]) / rx - 0.5
        return np.stack([col, row], axis=-1)

    def pixel_centres(self) -> np.ndarray:
        """Ego-frame coordinates (H, W, 2) [m] of every drawn pixel's centre: where the renderer's
        geometry puts it (see to_pixels), what a reader of the raster locates things by. Read half a
        pixel forward and left of it, the sensor occupancy placed every car 0.47 m off."""
        rx, ry = self.resolution
        x = self.x_range[1] - (np.arange(self.height) + 1.0) * rx
        y = self.y_range[1] - (np.arange(self.width) + 1.0) * ry
        return np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1)


def widened(spec: BevSpec, lateral_m: float) -> BevSpec:
    """spec reaching at least lateral_m [m] to each side, at the same resolution, range ahead and
    behind, and history: the same raster with more columns on both sides."""
    _, ry = spec.resolution
    low, high = min(spec.y_range[0], -lateral_m), max(spec.y_range[1], lateral_m)
    extra_left = int(np.ceil((high - spec.y_range[1]) / ry - 1e-9))
    extra_right = int(np.ceil((spec.y_range[0] - low) / ry - 1e-9))
    width = spec.width + extra_left + extra_right
    while (spec.height * width) % 8:  # rasters are bit-packed: a column more, on each side in turn (8 at most)
        if extra_left <= extra_right:
            extra_left += 1
        else:
            extra_right += 1
        width += 1
    return BevSpec(spec.x_range, (spec.y_range[0] - extra_right * ry, spec.y_range[1] + extra_left * ry), spec.height,
                   width, spec.history_s)


BEV_PRESETS = {
    "highway": BevSpec(),
    # the paper's BEV (nuScenes practice): 60 m x 30 m centred on the ego, 100 x 100 cells
    "paper": BevSpec(x_range=(-30.0, 30.0), y_range=(-15.0, 15.0), height=100, width=100),
}


def bev_preset(name: str) -> BevSpec:
    if name not in BEV_PRESETS:
        raise ValueError(f"unknown BEV preset {name!r}; choose one of {sorted(BEV_PRESETS)}")
    return BEV_PRESETS[name]


@dataclass(frozen=True)
class SensorFrame:
    """What is seen at one past time, right-handed world frame.

    ego_xy: (2,) [m]; ego_yaw: [rad]; agent_boxes: (N, 5) float BoxColumn [x m, y m, yaw rad, length m, width m].
    """

    ego_xy: np.ndarray
    ego_yaw: float
    agent_boxes: np.ndarray


class BevRenderer:
    """Draws BEV rasters of one road map for any ego pose."""

    def __init__(self, spec: BevSpec, road_map: RoadMap):
        spec.validate()
        road_map.validate()
        self.spec = spec
        self.road_map = road_map
        self._quad_centres = road_map.drivable_quads.mean(axis=1)
        self._quad_radius = np.linalg.norm(road_map.drivable_quads - self._quad_centres[:, None], axis=-1).max(axis=1) if len(road_map.drivable_quads) else np.zeros(0)
        self._dash_mid = road_map.dashes.mean(axis=1)
        self._lines_by_class = {
            cls: [line for line, c in zip(road_map.lines, road_map.line_classes) if c == cls] for cls in MapClass
        }

    def _canvas(self) -> tuple[Image.Image, ImageDraw.ImageDraw]:
        image = Image.new("1", (self.spec.width, self.spec.height), 0)
        return image, ImageDraw.Draw(image)

    def _draw_lines(self, lines: list[np.ndarray], ego_xy: np.ndarray, ego_yaw: float) -> np.ndarray:
        image, draw = self._canvas()
        reach = self.spec.radius + SAMPLE_MARGIN_M
        for line in lines:
            near = np.linalg.norm(line - ego_xy, axis=1) < reach
            if not near.any():
                continue
            idx = np.flatnonzero(near)
            pts = self.spec.to_pixels(world_to_ego(line[idx[0]: idx[-1] + 1], ego_xy, ego_yaw))
            draw.line([tuple(p) for p in pts], fill=1, width=1)
        return np.asarray(image, dtype=bool)

    def _draw_drivable(self, ego_xy: np.ndarray, ego_yaw: float) -> np.ndarray:
        image, draw = self._canvas()
        near = np.linalg.norm(self._quad_centres - ego_xy, axis=1) < self.spec.radius + self._quad_radius
        if near.any():
            pix = self.spec.to_pixels(world_to_ego(self.road_map.drivable_quads[near], ego_xy, ego_yaw))
            for quad in pix:
                draw.polygon([tuple(p) for p in quad], fill=1, outline=1)
        return np.asarray(image, dtype=bool)

    def _draw_dashes(self, ego_xy: np.ndarray, ego_yaw: float) -> np.ndarray:
        image, draw = self._canvas()
        if len(self._dash_mid):
            near = np.linalg.norm(self._dash_mid - ego_xy, axis=1) < self.spec.radius + SAMPLE_MARGIN_M
            for seg in self.spec.to_pixels(world_to_ego(self.road_map.dashes[near], ego_xy, ego_yaw)):
                draw.line([tuple(seg[0]), tuple(seg[1])], fill=1, width=1)
        return np.asarray(image, dtype=bool)

    def _draw_agents(self, frame: SensorFrame) -> np.ndarray:
        image, draw = self._canvas()
        boxes = np.asarray(frame.agent_boxes, dtype=np.float64).reshape(-1, 5)
        if len(boxes):
            near = np.linalg.norm(boxes[:, :2] - frame.ego_xy, axis=1) < self.spec.radius + np.hypot(boxes[:, BoxColumn.LENGTH], boxes[:, BoxColumn.WIDTH])
            boxes = boxes[near]
        if len(boxes):
            corners = box_corners(boxes[:, :2], boxes[:, BoxColumn.YAW], boxes[:, BoxColumn.LENGTH], boxes[:, BoxColumn.WIDTH])
            for quad in self.spec.to_pixels(world_to_ego(corners, frame.ego_xy, frame.ego_yaw)):
                draw.polygon([tuple(p) for p in quad], fill=1, outline=1)
        return np.asarray(image, dtype=bool)

    def render(self, frames: list[SensorFrame]) -> np.ndarray:
        """Raster (C, H, W) bool from the sensor frames at spec.history_s (oldest first; last is now)."""
        if len(frames) != len(self.spec.history_s):
            raise ValueError(f"BevRenderer.render: expected {len(self.spec.history_s)} frames, got {len(frames)}")
        now = frames[-1]
        layers = [
            self._draw_drivable(now.ego_xy, now.ego_yaw),
            self._draw_lines(self._lines_by_class[MapClass.BOUNDARY], now.ego_xy, now.ego_yaw),
            self._draw_lines(self._lines_by_class[MapClass.CENTRELINE], now.ego_xy, now.ego_yaw),
        ]
        for frame in frames:
            layers.append(self._draw_dashes(frame.ego_xy, frame.ego_yaw))
            layers.append(self._draw_agents(frame))
        return np.stack(layers)

