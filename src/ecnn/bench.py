"""Ensemble speed: experts alone against the full ensemble, and gate training from the cache.

For one image and 1, 100 and 1000 candidates: each expert alone (all cores), the ensemble with
each gate, ``ensemble_over_slowest`` (ensemble time / slowest expert's) and
``critical_path_ratio`` = ensemble time / max(slowest expert, sum of expert CPU time / cores),
the least an ensemble could take on this many cores. Then one gate-training epoch read from the
expert-output cache against the same epoch recomputing the experts (``cache_speedup``). Used by
``benchmarks/ensemble.py`` and ``ecnn bench``.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ecnn.cache import ExpertCache
from ecnn.data.sample import Sample
from ecnn.data.store import SceneStore, SceneWriter
from ecnn.ensemble import Ensemble
from ecnn.experts import Expert, create
from ecnn.gating import GATES
from ecnn.gating import create as create_gate
from ecnn.grasp import GraspBatch
from ecnn.train.gates import GateData, GateTrainConfig, collect, fit_gate

EXPERTS = ("ggcnn", "ggcnn-rgb", "gqcnn", "grconvnet")


def scene(size: int = 300, seed: int = 0) -> Sample:
    """A simulator-sized synthetic view: a box on a table 0.6 m below the camera."""
    rng = np.random.default_rng(seed)
    depth = np.full((size, size), 0.6, np.float32)
    depth[110:190, 130:170] = 0.55
    return Sample(rng.integers(0, 255, (size, size, 3), dtype=np.uint8), depth, f"bench{seed}")


def candidates(n: int, size: int = 300, seed: int = 0) -> GraspBatch:
    """``n`` random candidates inside the image."""
    rng = np.random.default_rng(seed)
    return GraspBatch.create(
        rng.uniform(20, size - 20, n),
        rng.uniform(20, size - 20, n),
        0.56,
        rng.uniform(10, 60, n),
        rng.uniform(-1.5, 1.5, n),
    )


def timing_ms(fn: Callable[[], object], repeats: int, warmup: int = 1) -> dict[str, float]:
    """Median and minimum wall time (ms) and median process CPU time (ms) of ``fn``."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c, t = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return {
        "median": round(1000 * statistics.median(wall), 2),
        "min": round(1000 * min(wall), 2),
        "cpu": round(1000 * statistics.median(cpu), 2),
    }


def _experts(names: Sequence[str], weights: str | None) -> list[Expert]:
    return [create(n, weights=weights) for n in names]


def latency(
    experts: list[Expert], sizes: Sequence[int], repeats: int, cores: int
) -> dict[str, Any]:
    """Per candidate count: experts alone, the ensemble with each gate, and the two ratios."""
    obs = scene()
    out: dict[str, Any] = {}
    gates = {kind: create_gate(kind, len(experts)) for kind in GATES}
    for n in sizes:
        g = candidates(n)
        reps = max(1, repeats if n <= 100 else repeats // 3)
        torch.set_num_threads(cores)
        alone = {e.name: timing_ms(lambda e=e, g=g: e.score(obs, g), reps) for e in experts}
        slowest = max(v["median"] for v in alone.values())
        bound = max(slowest, sum(v["cpu"] for v in alone.values()) / cores)
        row: dict[str, Any] = {
            "experts_ms": alone,
            "slowest_expert_ms": slowest,
            "critical_path_ms": round(bound, 2),
            "ensemble": {},
        }
        for kind, gate in gates.items():
            ens = Ensemble(experts, gate, cores=cores)
            t = timing_ms(lambda ens=ens, g=g: ens.score(obs, g), reps)
            ens.close()
            row["ensemble"][kind] = {
                "ms": t,
                "ensemble_over_slowest": round(t["median"] / slowest, 3),
                "critical_path_ratio": round(t["median"] / bound, 3),
            }
        out[str(n)] = row
    torch.set_num_threads(cores)
    return out


def cache_speedup(experts: list[Expert], scenes: int, grasps: int, seed: int = 0) -> dict[str, Any]:
    """Per trainable gate: one training epoch reading the expert opinions from the cache vs.
    the same epoch recomputing them. The gate's own inputs are prepared once for both."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rng = np.random.default_rng(seed)
        with SceneWriter(root / "ds") as w:
            for i in range(scenes):
                s = scene(seed=i)
                w.write(
                    s.replace(
                        scene_id=f"s{i:03d}",
                        grasps=candidates(grasps, seed=i),
                        object_id=f"random:{600 + i}",
                        labels=rng.integers(0, 2, grasps).astype(np.int8),
                    )
                )
        ds = SceneStore(root / "ds")
        cache = ExpertCache(root / "cache", ds)
        t0 = time.perf_counter()
        cache.build(experts)
        build_s = time.perf_counter() - t0
        samples = [ds[i] for i in range(len(ds))]
        fps = [e.fingerprint for e in experts]

        def from_cache() -> np.ndarray:
            return np.concatenate([cache.outputs(fps, s.scene_id) for s in samples])

        def recomputed() -> np.ndarray:
            return np.concatenate(
                [np.stack([e.score(s, s.grasps) for e in experts], axis=1) for s in samples]
            )

        out: dict[str, Any] = {
            "scenes": scenes,
            "grasps_per_scene": grasps,
            "cache_build_s": round(build_s, 3),
        }
        for kind in ("constant", "image", "grasp-image"):
            gate = create_gate(kind, len(experts))
            data = collect(cache, experts, list(range(len(ds))), gate)
            cfg = GateTrainConfig(kind, "", "", "", epochs=1, patience=1)

            def epoch(
                opinions: Callable[[], np.ndarray],
                data: GateData = data,
                kind: str = kind,
                cfg: GateTrainConfig = cfg,
            ) -> None:
                data.q = opinions().astype(np.float64)
                fit_gate(create_gate(kind, len(experts)), data, data, cfg)

            cached = timing_ms(lambda epoch=epoch: epoch(from_cache), 2)
            again = timing_ms(lambda epoch=epoch: epoch(recomputed), 2)
            out[kind] = {
                "epoch_from_cache_ms": cached["median"],
                "epoch_recomputing_experts_ms": again["median"],
                "cache_speedup": round(again["median"] / cached["median"], 1),
            }
    return out


def run(
    quick: bool = False,
    names: Sequence[str] = EXPERTS,
    weights: str | None = None,
    cores: int | None = None,
) -> dict[str, Any]:
    """The whole benchmark; ``quick`` is the size ``ecnn bench`` runs (under a minute here)."""
    cores = cores or len(os.sched_getaffinity(0))
    experts = _experts(names, weights)
    t0 = time.perf_counter()
    lat = latency(experts, (1, 100, 1000), 3 if quick else 10, cores)
    grasp_image = [lat[n]["ensemble"]["grasp-image"]["ms"]["median"] for n in ("1", "1000")]
    cache = cache_speedup(experts, 4 if quick else 16, 16 if quick else 64)
    result = {
        "cores": cores,
        "torch": torch.__version__,
        "quick": quick,
        "load_average_before": os.getloadavg(),
        "experts": [e.name for e in experts],
        "weights": [e.weights.tag if e.weights else "random-init" for e in experts],
        "latency": lat,
        "latency_growth_1_to_1000": round(grasp_image[1] / grasp_image[0], 2),
        "cache": cache,
        "targets": {
            "critical_path_ratio_cpu": 1.1,
            "ensemble_over_slowest_gpu": 1.1,
            "cache_speedup": 50,
        },
    }
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    result["load_average_after"] = os.getloadavg()
    return result
