"""Classification metrics of grasp qualities, with bootstrap intervals over scenes."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from sklearn.metrics import balanced_accuracy_score, log_loss, roc_auc_score

from ecnn.experts.calibration import expected_calibration_error

THRESHOLD = 0.5


def accuracy(q: np.ndarray, y: np.ndarray, threshold: float = THRESHOLD) -> float:
    """The paper's accuracy: correctly labelled successes and failures over all grasps."""
    return float(np.mean((q >= threshold) == (y == 1)))


def balanced_accuracy(q: np.ndarray, y: np.ndarray, threshold: float = THRESHOLD) -> float:
    """Mean of the success and failure recalls."""
    return float(balanced_accuracy_score(y == 1, q >= threshold))


def roc_auc(q: np.ndarray, y: np.ndarray) -> float:
    """Area under the ROC curve (NaN when only one class is present)."""
    return float(roc_auc_score(y, q)) if len(np.unique(y)) == 2 else float("nan")


def logloss(q: np.ndarray, y: np.ndarray) -> float:
    """Binary cross-entropy of the qualities as probabilities."""
    return float(log_loss(y, np.clip(q, 1e-6, 1 - 1e-6), labels=[0, 1]))


METRICS: dict[str, Callable[[np.ndarray, np.ndarray], float]] = {
    "accuracy": accuracy,
    "balanced_accuracy": balanced_accuracy,
    "roc_auc": roc_auc,
    "log_loss": logloss,
    "ece": expected_calibration_error,
}


def bootstrap(
    metric: Callable[[np.ndarray, np.ndarray], float],
    q: np.ndarray,
    y: np.ndarray,
    scenes: np.ndarray,
    rounds: int = 1000,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float, float]:
    """``(value, low, high)``: the metric and its percentile interval, resampling whole scenes."""
    value = metric(q, y)
    ids, inverse = np.unique(scenes, return_inverse=True)
    groups = [np.flatnonzero(inverse == k) for k in range(len(ids))]
    rng = np.random.default_rng(seed)
    stats = []
    for _ in range(rounds):
        pick = np.concatenate([groups[k] for k in rng.integers(0, len(groups), len(groups))])
        stats.append(metric(q[pick], y[pick]))
    stats = np.asarray(stats, dtype=np.float64)
    stats = stats[np.isfinite(stats)]
    if len(stats) == 0:
        return value, float("nan"), float("nan")
    tail = (1 - level) / 2 * 100
    return value, float(np.percentile(stats, tail)), float(np.percentile(stats, 100 - tail))


def summarize(
    q: np.ndarray, y: np.ndarray, scenes: np.ndarray, rounds: int = 1000, seed: int = 0
) -> dict[str, dict[str, float]]:
    """Every metric of :data:`METRICS` with its 95 % bootstrap interval over scenes."""
    q, y = np.asarray(q, dtype=np.float64), np.asarray(y)
    out = {}
    for name, fn in METRICS.items():
        value, low, high = bootstrap(fn, q, y, scenes, rounds, seed)
        out[name] = {"value": value, "low": low, "high": high}
    return out
