"""Step 7's geometry: where the fallback stop goes. In the lane when the caller gives its centre
line (a stop in the lane is the minimal-risk manoeuvre; holding the current steering drifts across
lanes or off the road), blending from the ego's pose onto the lane over a speed-dependent length;
otherwise along the current curvature.
"""
from __future__ import annotations

import numpy as np

from cogad.safety.geometry import along_polyline, arc_length, wrap_angle
from cogad.safety.validate import usable_lane

MAX_LANE_OFFSET_M = 3.0  # farther from the lane centre than this, the lane is not the ego's
MAX_LANE_HEADING_RAD = 0.6  # (34 deg) a lane heading farther from the car's heading is not the one it is in


def arc_path(s: np.ndarray, curvature: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """x, y, yaw, curvature at arc lengths s along a circle of the given curvature from the origin."""
    yaw = curvature * s
    if abs(curvature) > 1e-6:
        x, y = np.sin(yaw) / curvature, (1 - np.cos(yaw)) / curvature
    else:
        x, y = s.copy(), np.zeros_like(s)
    return x, y, yaw, np.full_like(s, curvature)


def lane_path(s: np.ndarray, lane: np.ndarray, speed: float) -> tuple[tuple[np.ndarray, ...] | None, str]:
    """x, y, yaw, curvature at arc lengths s: from the origin onto the lane centre (K, 2), or None
    with the reason the lane cannot be used."""
    lane, _ = usable_lane(lane)  # the pipeline's own check, for a caller of the fallback alone
    if lane is None:
        return None, "lane_unusable"
    seg = np.diff(lane, axis=0)
    seg_len = np.linalg.norm(seg, axis=-1)
    keep = np.r_[True, seg_len > 1e-6]
    lane = lane[keep]
    if len(lane) < 2:
        return None, "lane_unusable"
    arc = arc_length(lane)
    # the projection of the ego (the origin) onto the polyline
    a, d = lane[:-1], np.diff(lane, axis=0)
    u = np.clip(-(a * d).sum(-1) / (d * d).sum(-1), 0.0, 1.0)
    foot = a + u[:, None] * d
    k = int(np.argmin(np.linalg.norm(foot, axis=-1)))
    offset = -foot[k]  # the ego relative to its lane-centre foot point
    heading = np.arctan2(d[k, 1], d[k, 0])
    if np.linalg.norm(offset) > MAX_LANE_OFFSET_M:
        return None, "lane_too_far"
    if abs(wrap_angle(heading)) > MAX_LANE_HEADING_RAD:
        return None, "lane_heading_differs"
    s0 = arc[k] + u[k] * np.linalg.norm(d[k])
    blend = max(10.0, 2.0 * speed)  # [m] the offset fades out smoothly over this length
    # the geometry on a regular grid (a stop repeats its last arc length: no direction there)
    grid = np.arange(0.0, max(float(np.max(s)), 0.0) + 1.0, 0.25)
    centre = along_polyline(lane, s0 + grid)  # past the lane's end: straight on
    w = 0.5 * (1.0 + np.cos(np.pi * np.minimum(grid / blend, 1.0)))
    xy = centre + w[:, None] * offset
    step = np.gradient(xy, axis=0)
    yaw = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    curvature = np.gradient(yaw, grid)
    return tuple(np.interp(s, grid, v) for v in (xy[:, 0], xy[:, 1], yaw, curvature)), ""
