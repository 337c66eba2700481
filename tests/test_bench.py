"""The ensemble benchmark computes its ratios from its own timings."""

from __future__ import annotations

import pytest

from ecnn.bench import cache_speedup, latency
from ecnn.experts import create


@pytest.fixture(scope="module")
def experts():
    return [create("ggcnn"), create("gqcnn")]


def test_latency_ratios_follow_their_definitions(experts):
    out = latency(experts, (1, 10), repeats=1, cores=2)
    for row in out.values():
        slowest = max(v["median"] for v in row["experts_ms"].values())
        assert row["slowest_expert_ms"] == slowest
        bound = max(slowest, sum(v["cpu"] for v in row["experts_ms"].values()) / 2)
        assert row["critical_path_ms"] == pytest.approx(bound, abs=0.01)
        for kind in ("average", "constant", "image", "grasp-image"):
            e = row["ensemble"][kind]
            assert e["ensemble_over_slowest"] == pytest.approx(
                e["ms"]["median"] / slowest, abs=1e-3
            )
            assert e["critical_path_ratio"] == pytest.approx(e["ms"]["median"] / bound, abs=1e-3)


def test_cache_speedup_is_measured_per_gate(experts):
    out = cache_speedup(experts, scenes=2, grasps=4)
    for kind in ("constant", "image", "grasp-image"):
        r = out[kind]
        assert r["epoch_from_cache_ms"] > 0
        assert r["cache_speedup"] == pytest.approx(
            r["epoch_recomputing_experts_ms"] / r["epoch_from_cache_ms"], abs=0.051
        )
