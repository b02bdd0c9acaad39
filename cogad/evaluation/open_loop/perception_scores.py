"""Matching-based perception scores, in the nuScenes and MapTR habits.

Detection: nuScenes' average precision (precision at 101 recall points, recalls up to 0.1 and
precisions below 0.1 clipped away) with centre-distance matching (thresholds 0.5, 1, 2, 4 m, as
nuScenes' detection score), class-agnostic. Map: average precision with Chamfer-distance matching
per map class (thresholds 0.5, 1.0, 1.5 m, as MapTR), averaged over the classes present.
Matching is greedy in order of decreasing score: each prediction takes the nearest unmatched ground
truth within the threshold.
"""
from __future__ import annotations

import numpy as np

DET_THRESHOLDS_M = (0.5, 1.0, 2.0, 4.0)
MAP_THRESHOLDS_M = (0.5, 1.0, 1.5)


def average_precision(scores: np.ndarray, true_positive: np.ndarray, num_truth: int) -> float:
    """All-point interpolated AP from per-prediction scores and TP flags (any order)."""
    if num_truth == 0:
        return float("nan")
    if len(scores) == 0:
        return 0.0
    order = np.argsort(-scores, kind="stable")
    tp = np.cumsum(true_positive[order])
    precision = tp / np.arange(1, len(tp) + 1)
    recall = tp / num_truth
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    recall = np.r_[0.0, recall]
    return float(np.sum((recall[1:] - recall[:-1]) * envelope))


NUSCENES_MIN_RECALL = 0.1
NUSCENES_MIN_PRECISION = 0.1


def nuscenes_average_precision(scores: np.ndarray, true_positive: np.ndarray, num_truth: int) -> float:
    """nuScenes' detection AP (its `accumulate` and `calc_ap`): precision interpolated at 101 recall
    points (0 beyond the highest recall reached), the points up to NUSCENES_MIN_RECALL dropped,
    NUSCENES_MIN_PRECISION subtracted and floored at zero, the mean rescaled to [0, 1]."""
    if num_truth == 0:
        return float("nan")
    if len(scores) == 0:
        return 0.0
    order = np.argsort(-scores, kind="stable")
    tp = np.cumsum(true_positive[order]).astype(float)
    precision = tp / np.arange(1, len(tp) + 1)
    recall = tp / num_truth
    at = np.interp(np.linspace(0.0, 1.0, 101), recall, precision, right=0.0)
    clipped = np.maximum(at[round(100 * NUSCENES_MIN_RECALL) + 1:] - NUSCENES_MIN_PRECISION, 0.0)
    return float(np.mean(clipped)) / (1.0 - NUSCENES_MIN_PRECISION)


def greedy_match(distance: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """TP flags (P,) for predictions with distances (P, G) to the ground truth."""
    tp = np.zeros(len(scores), bool)
    taken = np.zeros(distance.shape[1], bool)
    for p in np.argsort(-scores, kind="stable"):
        if distance.shape[1] == 0:
            break
        d = np.where(taken, np.inf, distance[p])
        g = int(np.argmin(d))
        if d[g] <= threshold:
            taken[g] = True
            tp[p] = True
    return tp


class ApAccumulator:
    """Collects (scores, TP flags, number of ground truths) per threshold over many samples."""

    def __init__(self, thresholds, average_precision=average_precision):
        """average_precision: how one threshold's AP is computed (all-point, as MapTR, or
        nuscenes_average_precision)."""
        self.thresholds = tuple(thresholds)
        self.average_precision = average_precision
        self.scores = {t: [] for t in self.thresholds}
        self.tps = {t: [] for t in self.thresholds}
        self.truths = 0

    def add(self, distance: np.ndarray, scores: np.ndarray) -> None:
        self.truths += distance.shape[1]
        for t in self.thresholds:
            self.scores[t].append(scores)
            self.tps[t].append(greedy_match(distance, scores, t))

    def result(self) -> dict[str, float]:
        out = {}
        for t in self.thresholds:
            s = np.concatenate(self.scores[t]) if self.scores[t] else np.zeros(0)
            tp = np.concatenate(self.tps[t]) if self.tps[t] else np.zeros(0, bool)
            out[f"ap@{t}m"] = self.average_precision(s, tp, self.truths)
        values = [v for v in out.values() if np.isfinite(v)]
        out["mAP"] = float(np.mean(values)) if values else float("nan")
        return out


def chamfer(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Symmetric Chamfer distance (P, G) [m] between polylines pred (P, K, 2) and truth (G, L, 2)."""
    if len(pred) == 0 or len(truth) == 0:
        return np.zeros((len(pred), len(truth)))
    d = np.linalg.norm(pred[:, None, :, None] - truth[None, :, None], axis=-1)  # (P, G, K, L)
    return 0.5 * (d.min(3).mean(2) + d.min(2).mean(2))
