"""Beyond the paper: per-expert Platt calibration, a stacking baseline and the oracle bound."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.linear_model import LogisticRegression

from ecnn.experts.calibration import Platt, logit, sigmoid

__all__ = [
    "PlattCalibration",
    "Stacking",
    "expert_correct",
    "logit",
    "oracle_correct",
    "sigmoid",
]


def _check(q: np.ndarray, y: np.ndarray) -> None:
    if q.ndim != 2 or len(q) != len(y):
        raise ValueError(f"need (N, n) qualities and N labels, got {q.shape} and {len(y)}")
    if len(np.unique(y)) < 2:
        raise ValueError("fitting needs both successes and failures among the labels")


@dataclass
class PlattCalibration:
    """``q_i' = sigmoid(a_i * logit(q_i) + b_i)`` per expert, fitted on gate-train labels."""

    a: np.ndarray
    b: np.ndarray

    @classmethod
    def fit(cls, q: np.ndarray, y: np.ndarray) -> PlattCalibration:
        """Fit one (a, b) per expert column of ``q`` by logistic regression."""
        _check(q, y)
        fits = [Platt.fit(q[:, i], y) for i in range(q.shape[1])]
        return cls(np.array([f.a for f in fits]), np.array([f.b for f in fits]))

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Calibrated qualities, same shape as ``q`` ``(N, n)``."""
        return sigmoid(self.a * logit(q) + self.b)

    def to_dict(self) -> dict[str, list[float]]:
        return {"a": self.a.tolist(), "b": self.b.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, list[float]]) -> PlattCalibration:
        return cls(np.asarray(d["a"], dtype=np.float64), np.asarray(d["b"], dtype=np.float64))


@dataclass
class Stacking:
    """Logistic regression on the experts' logits: a learned, input-independent combiner."""

    coef: np.ndarray
    intercept: float

    @classmethod
    def fit(cls, q: np.ndarray, y: np.ndarray) -> Stacking:
        """Fit on ``(N, n)`` expert qualities and binary labels."""
        _check(q, y)
        m = LogisticRegression(C=1.0).fit(logit(q), y)
        return cls(m.coef_[0].copy(), float(m.intercept_[0]))

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Stacked quality ``(N,)``."""
        return sigmoid(logit(q) @ self.coef + self.intercept)

    def to_dict(self) -> dict[str, list[float] | float]:
        return {"coef": self.coef.tolist(), "intercept": self.intercept}

    @classmethod
    def from_dict(cls, d: dict) -> Stacking:
        return cls(np.asarray(d["coef"], dtype=np.float64), float(d["intercept"]))


def expert_correct(q: np.ndarray, y: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """Per grasp and expert ``(N, n)``: does the expert classify the grasp right?"""
    return (q >= threshold) == (np.asarray(y)[:, None] == 1)


def oracle_correct(q: np.ndarray, y: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """Per grasp: does *any* expert classify it right? The bound a gate could reach."""
    return expert_correct(q, y, threshold).any(axis=1)
