"""A non-learned estimate of the ego speed from the raster alone: how far the painted dashes slide
backwards between history frames.

Each history frame is drawn in the ego frame of its own time (cogad.sim.raster), so a dash at world
position X appears at x_old = X - e at t - dt and at x_new = x_old - v dt at t. The rows' dash
profiles of the two frames are therefore one another shifted by v dt; the shift that best aligns
them (cross-correlation, refined to a fraction of a pixel by a parabola through the peak) gives v.

The dashes repeat every 12 m, so a long interval is ambiguous; the estimate is made first over the
shortest interval, where no speed on these roads moves a dash half a period, and then refined over
the longest one, searching only near the short interval's answer.

This is the fair baseline for a network that sees no ego state (the paper's setting): constant
velocity at the speed such a network could read from its input, not at the true speed.
"""
from __future__ import annotations

import numpy as np

from cogad.sim.raster import BevSpec

MAX_SPEED_MPS = 40.0
# the refinement searches this far [m] around the short interval's shift, scaled to the long one
REFINE_WINDOW_M = 2.0


def _dash_profiles(raster: np.ndarray, spec: BevSpec) -> tuple[np.ndarray, np.ndarray]:
    """(frames, H) dash pixel count per row, oldest first; and the frames' ages [s]."""
    names = spec.channel_names
    rows = [np.asarray(raster[names.index(f"dashes_t-{h:.1f}")], dtype=float).sum(axis=1) for h in spec.history_s]
    return np.stack(rows), np.asarray(spec.history_s, dtype=float)


def _best_shift(new: np.ndarray, old: np.ndarray, shifts_px: np.ndarray) -> float | None:
    """The shift k [pixels] maximising sum_r new(r) old(r - k), with a parabola through the peak;
    None where the profiles do not overlap at all. Row 0 is the front edge, so a dash that slid back
    by k pixels sits k rows further down in the newer frame."""
    scores = []
    for k in shifts_px:
        if k >= 0:
            a, b = new[k:], old[: len(old) - k]
        else:
            a, b = new[:k], old[-k:]
        scores.append(float(a @ b))
    scores = np.asarray(scores)
    if not np.any(scores > 0):
        return None
    i = int(np.argmax(scores))
    if 0 < i < len(scores) - 1:
        left, mid, right = scores[i - 1], scores[i], scores[i + 1]
        curvature = left - 2 * mid + right
        offset = 0.5 * (left - right) / curvature if curvature < 0 else 0.0
        return float(shifts_px[i] + np.clip(offset, -0.5, 0.5))
    return float(shifts_px[i])


def estimate_speed(raster: np.ndarray, spec: BevSpec) -> float | None:
    """The ego speed [m/s] read from the dashes of one raster (C, H, W), or None without dashes."""
    profiles, ages = _dash_profiles(raster, spec)
    if len(ages) < 2:
        raise ValueError("estimate_speed needs at least two history frames")
    rx = spec.resolution[0]
    newest = profiles[-1]
    short_dt = ages[-2] - ages[-1]
    # new(r) = old(r - k) with k = v dt / rx >= 0
    max_px = int(np.ceil(MAX_SPEED_MPS * short_dt / rx)) + 1
    coarse = _best_shift(newest, profiles[-2], np.arange(0, max_px + 1))
    if coarse is None:
        return None
    speed = coarse * rx / short_dt
    long_dt = ages[0] - ages[-1]
    if long_dt > short_dt:
        centre = speed * long_dt / rx
        window = REFINE_WINDOW_M * long_dt / short_dt / rx
        shifts = np.arange(max(0, int(np.floor(centre - window))), int(np.ceil(centre + window)) + 1)
        fine = _best_shift(newest, profiles[0], shifts)
        if fine is not None:
            speed = fine * rx / long_dt
    return float(np.clip(speed, 0.0, MAX_SPEED_MPS))


def estimate_speeds(rasters: np.ndarray, spec: BevSpec) -> tuple[np.ndarray, np.ndarray]:
    """(speeds (N,) [m/s], found (N,) bool) for rasters (N, C, H, W). Where no dash is visible the
    split's median estimate stands in (found False), so that every sample has a baseline plan."""
    estimates = [estimate_speed(r, spec) for r in rasters]
    found = np.array([e is not None for e in estimates], dtype=bool)
    values = np.array([e if e is not None else np.nan for e in estimates], dtype=float)
    fill = float(np.nanmedian(values)) if found.any() else 0.0
    return np.where(found, values, fill), found
