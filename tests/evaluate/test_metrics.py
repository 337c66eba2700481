"""Accuracy as the paper defines it, calibration error and scene-bootstrap intervals."""

from __future__ import annotations

import numpy as np
import pytest

from ecnn.evaluate.metrics import (
    accuracy,
    balanced_accuracy,
    bootstrap,
    expected_calibration_error,
    roc_auc,
    summarize,
)


def test_accuracy_counts_successes_and_failures():
    q = np.array([0.9, 0.6, 0.4, 0.1, 0.5])
    y = np.array([1, 0, 0, 1, 1])
    assert accuracy(q, y) == pytest.approx(3 / 5)
    # 2 of 3 successes and 1 of 2 failures right
    assert balanced_accuracy(q, y) == pytest.approx((2 / 3 + 1 / 2) / 2)
    assert roc_auc(q, np.ones(5)) != roc_auc(q, np.ones(5))  # NaN with one class


def test_ece_is_zero_when_calibrated_and_large_when_not():
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 1, 20000)
    y = (rng.uniform(0, 1, 20000) < q).astype(int)
    assert expected_calibration_error(q, y) < 0.02
    assert expected_calibration_error(np.where(y == 1, 0.6, 0.4), 1 - y) > 0.5


def test_bootstrap_interval_contains_value_and_shrinks_with_data():
    rng = np.random.default_rng(1)

    def data(scenes):
        y = rng.integers(0, 2, scenes * 10)
        q = np.clip(y * 0.3 + rng.uniform(0, 0.6, len(y)), 0, 1)
        return q, y, np.repeat(np.arange(scenes), 10)

    v, lo, hi = bootstrap(accuracy, *data(20), rounds=200)
    assert lo <= v <= hi
    _, lo2, hi2 = bootstrap(accuracy, *data(200), rounds=200)
    assert hi2 - lo2 < hi - lo
    s = summarize(*data(10), rounds=50)
    assert set(s) == {"accuracy", "balanced_accuracy", "roc_auc", "log_loss", "ece"}
    assert all(s[m]["low"] <= s[m]["value"] + 1e-9 for m in s)
