"""Classification metrics of grasp qualities, with cluster-bootstrap intervals over objects.

Scenes of one object are not independent, so every interval resamples whole *groups* (the
evaluation passes object ids): each round draws as many groups as there are, with replacement,
and keeps all grasps of every drawn group. A resample is the same as weighting each grasp by the
number of times its group was drawn, so the metrics of all rounds are computed at once from a
``(rounds, N)`` weight matrix (:func:`resample_weights`, :data:`WEIGHTED`), the same draws and
values as the resampled arrays give.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.stats import binomtest, rankdata

from ecnn.experts.calibration import expected_calibration_error

THRESHOLD = 0.5
LEVEL = 0.95


def accuracy(q: np.ndarray, y: np.ndarray, threshold: float = THRESHOLD) -> float:
    """The paper's accuracy: correctly labelled successes and failures over all grasps."""
    return float(np.mean((q >= threshold) == (y == 1)))


def balanced_accuracy(q: np.ndarray, y: np.ndarray, threshold: float = THRESHOLD) -> float:
    """Mean of the success and failure recalls (the recall of a class absent is left out)."""
    said, real = q >= threshold, y == 1
    recalls = [np.mean(said[m] == want) for m, want in ((real, True), (~real, False)) if m.any()]
    return float(np.mean(recalls))


def roc_auc(q: np.ndarray, y: np.ndarray) -> float:
    """Area under the ROC curve (NaN when only one class is present): the Mann-Whitney
    probability that a success scores above a failure, ties counting half."""
    real = y == 1
    n_pos, n_neg = int(real.sum()), int((~real).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(q)
    return float((ranks[real].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def logloss(q: np.ndarray, y: np.ndarray) -> float:
    """Binary cross-entropy of the qualities as probabilities (clipped to [1e-6, 1 - 1e-6])."""
    p = np.clip(q, 1e-6, 1 - 1e-6)
    return float(-np.mean(np.where(y == 1, np.log(p), np.log1p(-p))))


METRICS: dict[str, Callable[[np.ndarray, np.ndarray], float]] = {
    "accuracy": accuracy,
    "balanced_accuracy": balanced_accuracy,
    "auc": roc_auc,
    "log_loss": logloss,
    "ece": expected_calibration_error,
}
"""The metrics of every evaluation row, by their JSON key."""


def resamples(groups: np.ndarray, rounds: int, seed: int) -> list[np.ndarray]:
    """``rounds`` cluster-bootstrap index sets: whole groups drawn with replacement."""
    _, inverse = np.unique(np.asarray(groups), return_inverse=True)
    members = [np.flatnonzero(inverse == k) for k in range(inverse.max() + 1)]
    rng = np.random.default_rng(seed)
    return [
        np.concatenate([members[k] for k in rng.integers(0, len(members), len(members))])
        for _ in range(rounds)
    ]


def percentile_interval(stats: list[float], level: float = LEVEL) -> list[float]:
    """``[low, high]``: the central ``level`` percentile interval of the finite statistics."""
    s = np.asarray(stats, dtype=np.float64)
    s = s[np.isfinite(s)]
    if len(s) == 0:
        return [float("nan"), float("nan")]
    tail = (1 - level) / 2 * 100
    return [float(np.percentile(s, tail)), float(np.percentile(s, 100 - tail))]


def resample_weights(groups: np.ndarray, rounds: int, seed: int) -> np.ndarray:
    """``(rounds, N)``: how often each grasp's group is drawn in each round (the draws of
    :func:`resamples`)."""
    _, inverse = np.unique(np.asarray(groups), return_inverse=True)
    n = int(inverse.max()) + 1
    rng = np.random.default_rng(seed)
    counts = np.stack([np.bincount(rng.integers(0, n, n), minlength=n) for _ in range(rounds)])
    return counts[:, inverse].astype(np.float64)


def _ratio(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(b > 0, a / np.where(b > 0, b, 1), np.nan)


def _w_accuracy(q: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    return _ratio(w @ ((q >= THRESHOLD) == (y == 1)), w.sum(axis=1))


def _w_balanced_accuracy(q: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    said, real = q >= THRESHOLD, y == 1
    recalls = np.stack(
        [_ratio(w @ (said & real), w @ real), _ratio(w @ (~said & ~real), w @ ~real)]
    )
    return np.nanmean(recalls, axis=0)


def _w_auc(q: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    order = np.argsort(q, kind="stable")
    _, starts = np.unique(q[order], return_index=True)
    real = (y == 1)[order]
    ws = w[:, order]
    pos = np.add.reduceat(ws * real, starts, axis=1)
    neg = np.add.reduceat(ws * ~real, starts, axis=1)
    below = np.cumsum(neg, axis=1) - neg
    return _ratio((pos * (below + 0.5 * neg)).sum(axis=1), pos.sum(axis=1) * neg.sum(axis=1))


def _w_logloss(q: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    p = np.clip(q, 1e-6, 1 - 1e-6)
    return _ratio(w @ np.where(y == 1, -np.log(p), -np.log1p(-p)), w.sum(axis=1))


def _w_ece(q: np.ndarray, y: np.ndarray, w: np.ndarray, bins: int = 10) -> np.ndarray:
    which = np.clip(np.digitize(q, np.linspace(0, 1, bins + 1)[1:-1]), 0, bins - 1)
    gap = sum(
        np.abs(w[:, m] @ (q[m] - (y[m] == 1))) for b in range(bins) if (m := which == b).any()
    )
    return _ratio(np.asarray(gap, dtype=np.float64) + 0 * w[:, 0], w.sum(axis=1))


WEIGHTED: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]] = {
    "accuracy": _w_accuracy,
    "balanced_accuracy": _w_balanced_accuracy,
    "auc": _w_auc,
    "log_loss": _w_logloss,
    "ece": _w_ece,
}
"""Each metric of :data:`METRICS` on every round at once: ``(q, y, weights (R, N)) -> (R,)``."""


def bootstrap(
    metric: Callable[[np.ndarray, np.ndarray], float],
    q: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray,
    rounds: int = 1000,
    seed: int = 0,
) -> tuple[float, list[float]]:
    """``(value, [low, high])``: the metric and its 95 % interval, resampling whole groups."""
    picks = resamples(groups, rounds, seed)
    return metric(q, y), percentile_interval([metric(q[p], y[p]) for p in picks])


def paired_difference(
    q_a: np.ndarray,
    q_b: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray,
    rounds: int = 1000,
    seed: int = 0,
    metric: Callable[[np.ndarray, np.ndarray], float] = accuracy,
) -> tuple[float, list[float]]:
    """``metric(a) - metric(b)`` on the same grasps and its paired cluster-bootstrap interval
    (both scored on the same resampled groups in every round)."""
    value = metric(q_a, y) - metric(q_b, y)
    name = next((k for k, fn in METRICS.items() if fn is metric), None)
    if name is not None:
        w, fn = resample_weights(groups, rounds, seed), WEIGHTED[name]
        return value, percentile_interval(list(fn(q_a, y, w) - fn(q_b, y, w)))
    picks = resamples(groups, rounds, seed)
    return value, percentile_interval([metric(q_a[p], y[p]) - metric(q_b[p], y[p]) for p in picks])


def summarize(
    q: np.ndarray, y: np.ndarray, groups: np.ndarray, rounds: int = 1000, seed: int = 0
) -> dict[str, float | list[float]]:
    """Every metric of :data:`METRICS` as ``NAME`` and its 95 % interval as ``NAME_ci``."""
    q, y = np.asarray(q, dtype=np.float64), np.asarray(y)
    w = resample_weights(groups, rounds, seed)
    out: dict[str, float | list[float]] = {}
    for name, fn in METRICS.items():
        out[name] = fn(q, y)
        out[f"{name}_ci"] = percentile_interval(list(WEIGHTED[name](q, y, w)))
    return out


def mcnemar(a: np.ndarray, b: np.ndarray) -> dict[str, float | int]:
    """Exact McNemar test of paired binary outcomes: two-sided binomial test on the discordant
    pairs (``a_only``: a succeeded where b failed; ``b_only`` the reverse)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    a_only, b_only = int((a & ~b).sum()), int((~a & b).sum())
    n = a_only + b_only
    p = 1.0 if n == 0 else float(binomtest(a_only, n, 0.5).pvalue)
    return {"a_only": a_only, "b_only": b_only, "p_value": p}
