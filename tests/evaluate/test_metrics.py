"""Accuracy as the paper defines it, calibration error, object-bootstrap intervals, McNemar."""

from __future__ import annotations

import numpy as np
import pytest

from ecnn.evaluate.metrics import (
    METRICS,
    WEIGHTED,
    accuracy,
    balanced_accuracy,
    bootstrap,
    expected_calibration_error,
    logloss,
    mcnemar,
    paired_difference,
    percentile_interval,
    resample_weights,
    resamples,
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


def test_metrics_agree_with_scikit_learn():
    from sklearn.metrics import balanced_accuracy_score, log_loss, roc_auc_score

    rng = np.random.default_rng(4)
    for n in (8, 60, 500):
        y = rng.integers(0, 2, n)
        q = np.round(rng.uniform(0, 1, n), 2)  # ties, as rounded qualities have
        if len(np.unique(y)) == 2:
            assert roc_auc(q, y) == pytest.approx(roc_auc_score(y, q), abs=1e-12)
        assert balanced_accuracy(q, y) == pytest.approx(balanced_accuracy_score(y == 1, q >= 0.5))
        expected = log_loss(y, np.clip(q, 1e-6, 1 - 1e-6), labels=[0, 1])
        assert logloss(q, y) == pytest.approx(expected, abs=1e-9)
        edges = np.linspace(0, 1, 11)
        which = np.clip(np.digitize(q, edges[1:-1]), 0, 9)
        ece = sum(
            (which == b).mean() * abs(q[which == b].mean() - y[which == b].mean())
            for b in range(10)
            if (which == b).any()
        )
        assert expected_calibration_error(q, y) == pytest.approx(ece, abs=1e-12)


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

    v, (lo, hi) = bootstrap(accuracy, *data(20), rounds=200)
    assert lo <= v <= hi
    _, (lo2, hi2) = bootstrap(accuracy, *data(200), rounds=200)
    assert hi2 - lo2 < hi - lo
    s = summarize(*data(10), rounds=50)
    metrics = ("accuracy", "balanced_accuracy", "auc", "log_loss", "ece")
    assert set(s) == set(metrics) | {f"{m}_ci" for m in metrics}
    assert all(s[f"{m}_ci"][0] <= s[m] + 1e-9 <= s[f"{m}_ci"][1] + 2e-9 for m in metrics)


def test_resampling_draws_whole_objects():
    groups = np.array(["a"] * 3 + ["b"] * 5 + ["c"] * 2)
    sizes = {"a": 3, "b": 5, "c": 2}
    for pick in resamples(groups, rounds=30, seed=0):
        drawn, counts = np.unique(groups[pick], return_counts=True)
        # three draws of whole objects: each drawn object appears with all its grasps, k times
        assert sum(c // sizes[g] for g, c in zip(drawn, counts, strict=True)) == 3
        assert all(c % sizes[g] == 0 for g, c in zip(drawn, counts, strict=True))


def test_object_clusters_widen_the_interval():
    # 10 objects x 20 scenes: all grasps of an object are right or wrong together, so the
    # object bootstrap must be far wider than a bootstrap that treats scenes as independent
    rng = np.random.default_rng(3)
    right = np.repeat(rng.integers(0, 2, 10), 20)
    y = np.ones(200, dtype=int)
    q = right.astype(float)
    _, (lo_obj, hi_obj) = bootstrap(accuracy, q, y, np.repeat(np.arange(10), 20), rounds=300)
    _, (lo_sc, hi_sc) = bootstrap(accuracy, q, y, np.arange(200), rounds=300)
    assert hi_obj - lo_obj > 2.5 * (hi_sc - lo_sc)


def test_paired_difference_interval():
    rng = np.random.default_rng(2)
    y = rng.integers(0, 2, 400)
    groups = np.repeat(np.arange(40), 10)
    good = np.where(y == 1, 0.8, 0.2)
    noisy = np.where(rng.uniform(size=400) < 0.3, 1 - good, good)
    diff, (lo, hi) = paired_difference(good, noisy, y, groups, rounds=200)
    assert diff == pytest.approx(accuracy(good, y) - accuracy(noisy, y))
    assert 0 < lo <= diff <= hi
    same, ci = paired_difference(good, good, y, groups, rounds=50)
    assert same == 0 and ci == [0.0, 0.0]


def test_exact_mcnemar_on_discordant_pairs():
    a = np.array([1] * 8 + [0] * 1 + [1] * 20 + [0] * 5, dtype=bool)
    b = np.array([0] * 8 + [1] * 1 + [1] * 20 + [0] * 5, dtype=bool)
    t = mcnemar(a, b)
    assert (t["a_only"], t["b_only"]) == (8, 1)
    assert t["p_value"] == pytest.approx(2 * (9 + 1) / 2**9)  # two-sided binomial, n = 9
    assert mcnemar(a, a)["p_value"] == 1.0


def test_weighted_rounds_equal_the_resampled_arrays():
    rng = np.random.default_rng(7)
    y = rng.integers(0, 2, 120)
    y[:10] = 1  # group 0 has successes only: some rounds lack failures
    q = np.round(rng.uniform(0, 1, 120), 2)
    groups = np.repeat(np.arange(12), 10)
    w = resample_weights(groups, 40, 3)
    picks = resamples(groups, 40, 3)
    for name, fn in METRICS.items():
        direct = np.array([fn(q[p], y[p]) for p in picks])
        assert np.allclose(WEIGHTED[name](q, y, w), direct, equal_nan=True), name
    s = summarize(q, y, groups, rounds=40, seed=3)
    assert s["auc_ci"] == pytest.approx(percentile_interval([roc_auc(q[p], y[p]) for p in picks]))
    one = np.zeros(120, int)  # only failures: AUC undefined in every round
    assert np.isnan(WEIGHTED["auc"](q, one, w)).all()
