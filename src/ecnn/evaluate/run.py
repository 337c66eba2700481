"""Evaluate experts and combiners on a test set: the accuracy table of the paper's Fig. 3.

Every expert and every combiner is scored on the same labelled grasps (invalid trials left
out; Cornell rectangles count as labelled grasps). Expert opinions come from the cache when one
is given for this dataset, otherwise the experts run. Intervals are 95 % bootstrap intervals
over scenes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ecnn.cache import ExpertCache
from ecnn.data import open_dataset
from ecnn.data.base import GraspDataset
from ecnn.ensemble import Ensemble, load_ensembles
from ecnn.errors import ConfigError
from ecnn.evaluate.metrics import bootstrap, summarize
from ecnn.experts.base import GenerativeExpert
from ecnn.gating.calibration import oracle_correct
from ecnn.grasp import GraspBatch, detection_accuracy


def ensemble_files(paths: Sequence[str | Path]) -> list[Path]:
    """Ensemble files named directly or found (``*.safetensors``) in the folders named."""
    files: list[Path] = []
    for p in map(Path, paths):
        files += sorted(p.glob("*.safetensors")) if p.is_dir() else [p]
    if not files:
        raise ConfigError(f"--ensemble {', '.join(map(str, paths))}: no ensemble files")
    return files


def _opinions(
    dataset: GraspDataset, ensembles: list[Ensemble], cache: ExpertCache | None
) -> tuple[list[tuple[int, GraspBatch, np.ndarray]], np.ndarray, np.ndarray]:
    experts = ensembles[0].experts
    per_scene, qs, ys = [], [], []
    for i in tqdm(range(len(dataset)), desc="evaluate", disable=None):
        sample = dataset[i]
        grasps, y = sample.labelled_grasps()
        if len(grasps) == 0:
            continue
        if cache is not None:
            q = cache.outputs([e.fingerprint for e in experts], sample.scene_id, grasps)
        else:
            q = ensembles[0].expert_qualities(sample, grasps)
        per_scene.append((i, grasps, q))
        qs.append(np.asarray(q, dtype=np.float64))
        ys.append(np.stack([np.full(len(y), i), y], axis=1))
    if not per_scene:
        raise ConfigError(f"--data {getattr(dataset, 'root', '')}: no labelled grasps to evaluate")
    yy = np.concatenate(ys)
    return per_scene, np.concatenate(qs), yy


def evaluate(
    data: str | Path,
    ensemble_paths: Sequence[str | Path],
    cache: str | Path | None = None,
    rounds: int = 1000,
    seed: int = 0,
    detection: bool = True,
) -> dict[str, Any]:
    """Metrics of every expert, every combiner and the oracle bound on the dataset ``data``."""
    files = ensemble_files(ensemble_paths)
    dataset = open_dataset(data)
    ensembles = load_ensembles(files)
    names = ensembles[0].names
    for f, e in zip(files, ensembles, strict=True):
        if e.names != names:
            raise ConfigError(f"--ensemble {f}: experts {e.names} differ from {names}")
    opened = None if cache is None else ExpertCache(cache, dataset)
    per_scene, q, sy = _opinions(dataset, ensembles, opened)
    scenes, y = sy[:, 0], sy[:, 1]
    rows: dict[str, Any] = {}
    for k, name in enumerate(names):
        rows[name] = {"kind": "expert", **summarize(q[:, k], y, scenes, rounds, seed)}
    for ens in ensembles:
        combined = np.concatenate(
            [ens.combine(dataset[i], g, qi).quality for i, g, qi in per_scene]
        )
        rows[ens.kind] = {"kind": "combiner", **summarize(combined, y, scenes, rounds, seed)}
    right = oracle_correct(q, y).astype(float)

    def oracle(_q: np.ndarray, r: np.ndarray) -> float:
        return float(np.mean(r))

    value, low, high = bootstrap(oracle, right, right, scenes, rounds, seed)
    rows["oracle"] = {"kind": "bound", "accuracy": {"value": value, "low": low, "high": high}}
    result: dict[str, Any] = {
        "data": str(data),
        "scenes": len(per_scene),
        "grasps": len(y),
        "positives": int((y == 1).sum()),
        "experts": names,
        "rows": rows,
        "best_expert": max(names, key=lambda n: rows[n]["accuracy"]["value"]),
    }
    if detection:
        result["detection"] = _detection(dataset, ensembles[0], per_scene)
    return result


def _detection(
    dataset: GraspDataset, ensemble: Ensemble, per_scene: list[tuple[int, GraspBatch, np.ndarray]]
) -> dict[str, float]:
    """IoU detection accuracy (top-1 proposal against the positive rectangles) per generative
    expert, on scenes that have positives."""
    out = {}
    for e in ensemble.experts:
        if not isinstance(e, GenerativeExpert):
            continue
        preds, truths = [], []
        for i, _, _ in per_scene:
            sample = dataset[i]
            positives = sample.rectangles("positives")
            if len(positives):
                preds.append(e.propose(sample, 1))
                truths.append(GraspBatch.from_rectangles(positives))
        out[e.name] = detection_accuracy(preds, truths, k=1) if preds else float("nan")
    return out


def table(result: dict[str, Any]) -> str:
    """The accuracy table as Markdown (value and 95 % interval per metric)."""
    metrics = ("accuracy", "balanced_accuracy", "roc_auc", "log_loss", "ece")
    lines = ["| | " + " | ".join(metrics) + " |", "|---" * (len(metrics) + 1) + "|"]
    for name, row in result["rows"].items():
        cells = []
        for m in metrics:
            v = row.get(m)
            cells.append("" if v is None else f"{v['value']:.3f} [{v['low']:.3f}, {v['high']:.3f}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
