"""Calibration of an expert's output: its score turned into the probability that a grasp lifts.

A Platt map ``p = sigmoid(a * logit(s) + b)`` is fitted on the physics-labelled grasps of the
expert's own validation objects (its source domain) and stored in its model card; the output
adapters apply it last, so ``Expert.score`` returns calibrated probabilities.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import balanced_accuracy_score, roc_auc_score

from ecnn.errors import ConfigError

EPS = 1e-4


def logit(q: np.ndarray) -> np.ndarray:
    """``log(q / (1 - q))`` with q clipped away from 0 and 1."""
    q = np.clip(np.asarray(q, dtype=np.float64), EPS, 1 - EPS)
    return np.log(q / (1 - q))


def sigmoid(z: np.ndarray) -> np.ndarray:
    """The logistic function."""
    return 1.0 / (1.0 + np.exp(-np.asarray(z, dtype=np.float64)))


def expected_calibration_error(q: np.ndarray, y: np.ndarray, bins: int = 10) -> float:
    """ECE: bin-size-weighted gap between mean quality and success rate, 10 equal bins."""
    q, y = np.asarray(q, dtype=np.float64), np.asarray(y)
    which = np.clip(np.digitize(q, np.linspace(0, 1, bins + 1)[1:-1]), 0, bins - 1)
    total = 0.0
    for b in range(bins):
        sel = which == b
        if sel.any():
            total += sel.mean() * abs(q[sel].mean() - (y[sel] == 1).mean())
    return float(total)


@dataclass(frozen=True)
class Platt:
    """``p = sigmoid(a * logit(s) + b)``: one expert's score to a probability."""

    a: float = 1.0
    b: float = 0.0

    @classmethod
    def fit(cls, scores: np.ndarray, labels: np.ndarray) -> Platt:
        """Fit ``(a, b)`` by logistic regression of binary ``labels`` on ``logit(scores)``."""
        y = np.asarray(labels).astype(int)
        if len(np.unique(y)) < 2:
            raise ConfigError("calibration needs both successes and failures among the labels")
        m = LogisticRegression(C=1e4).fit(logit(scores)[:, None], y)
        return cls(float(m.coef_[0, 0]), float(m.intercept_[0]))

    def __call__(self, scores: np.ndarray) -> np.ndarray:
        """Calibrated probabilities, same shape as ``scores``."""
        return sigmoid(self.a * logit(scores) + self.b)


def calibration_report(
    scores: np.ndarray, labels: np.ndarray, groups: np.ndarray, seed: int = 0
) -> tuple[Platt, dict[str, float]]:
    """The Platt map fitted on all ``scores``, with ECE before and after it, and the balanced
    accuracy (at 0.5) and ROC AUC of the calibrated scores.

    The "after" figures are cross-fitted: the objects (``groups``) are split in two halves, each
    half is scored with the map fitted on the other, so it is not measured on its own fit.
    """
    scores, y, groups = np.asarray(scores), np.asarray(labels).astype(int), np.asarray(groups)
    platt = Platt.fit(scores, y)
    names = np.unique(groups)
    half = set(np.random.default_rng(seed).permutation(names)[: len(names) // 2].tolist())
    first = np.array([g in half for g in groups])
    crossed = np.empty(len(scores))
    for part in (first, ~first):
        rest = ~part
        if not part.any():
            continue
        fit = Platt.fit(scores[rest], y[rest]) if len(np.unique(y[rest])) == 2 else platt
        crossed[part] = fit(scores[part])
    report = {
        "ece_before": expected_calibration_error(scores, y),
        "ece_after": expected_calibration_error(crossed, y),
        "balanced_accuracy_before": float(balanced_accuracy_score(y, scores >= 0.5)),
        "balanced_accuracy_after": float(balanced_accuracy_score(y, crossed >= 0.5)),
        "auc": float(roc_auc_score(y, scores)),
        "grasps": len(y),
        "objects": len(names),
        "success_rate": float(y.mean()),
    }
    return platt, report
