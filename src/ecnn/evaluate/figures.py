"""Figures of an evaluation: accuracy bars with intervals (the paper's Fig. 3), gate usage."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ecnn.evaluate.usage import gate_weights_of, top_experts
from ecnn.fileio import atomic_path

COLOURS = {"expert": "#7f8c8d", "combiner": "#2e86c1", "baseline": "#a93226", "oracle": "#d4ac0d"}


def accuracy_bars(result: dict[str, Any], path: str | Path) -> Path:
    """Bar chart of each row's accuracy with its 95 % interval (PNG)."""
    rows = result["rows"]
    names = [r["name"] for r in rows]
    values = [r["accuracy"] for r in rows]
    err = [
        [v - r["accuracy_ci"][0] for v, r in zip(values, rows, strict=True)],
        [r["accuracy_ci"][1] - v for v, r in zip(values, rows, strict=True)],
    ]
    fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(names), 3.6), dpi=120)
    ax.bar(names, values, yerr=err, capsize=3, color=[COLOURS[r["kind"]] for r in rows])
    ax.set_ylabel("accuracy (threshold 0.5)")
    ax.set_ylim(max(0.0, min(values) - 0.15), 1.0)
    ax.set_title(
        f"{result['grasps']} grasps, {result['scenes']} test scenes, {result['objects']} objects"
    )
    ax.tick_params(axis="x", rotation=35)
    fig.tight_layout()
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out


def mixed_scenes(dataset: Any, ensemble: Any) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Per scene with labelled grasps ``(index, number of distinct top experts)``, and how
    often each expert is the top one over all grasps."""
    found, counts = [], np.zeros(len(ensemble.names), dtype=int)
    for i in range(len(dataset)):
        sample = dataset[i]
        grasps, _ = sample.labelled_grasps()
        w = gate_weights_of(ensemble, sample, grasps) if len(grasps) else None
        if w is None:
            continue
        top = top_experts(w)
        counts += np.bincount(top[top >= 0], minlength=len(counts))
        found.append((i, len(np.unique(top))))
    return found, counts


def gate_weights(dataset: Any, ensemble: Any, path: str | Path, scenes: int = 3) -> Path:
    """Test scenes with their grasps coloured by the expert the gate trusts most (PNG).

    The scenes shown are those whose grasps have the most different top experts; where every
    grasp of every scene has the same top expert, the title says so. Each grasp is drawn as its
    closing axis; colour = the expert of highest weight, opacity = that weight.
    """
    found, counts = mixed_scenes(dataset, ensemble)
    mixed = sorted((s for s in found if s[1] > 1), key=lambda s: -s[1])
    picks = [i for i, _ in (mixed or found)[:scenes]] or [0]
    fig, axes = plt.subplots(1, len(picks), figsize=(3.2 * len(picks), 3.6), dpi=120, squeeze=False)
    palette = plt.get_cmap("tab10")
    for ax, i in zip(axes[0], picks, strict=True):
        sample = dataset[i]
        grasps, _ = sample.labelled_grasps()
        ax.imshow(sample.rgb)
        ax.set_axis_off()
        ax.set_title(sample.scene_id, fontsize=8)
        w = gate_weights_of(ensemble, sample, grasps) if len(grasps) else None
        if w is None:
            continue
        rects = grasps.rectangles()
        for k in range(len(grasps)):
            top = int(w[k].argmax())
            a, b = rects[k, [0, 3]].mean(axis=0), rects[k, [1, 2]].mean(axis=0)
            ax.plot(
                [a[0], b[0]], [a[1], b[1]], color=palette(top), alpha=float(w[k, top]), linewidth=2
            )
    handles = [
        plt.Line2D([], [], color=palette(k), linewidth=2, label=name)
        for k, name in enumerate(ensemble.names)
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    if mixed:
        title = (
            f"{ensemble.kind} gate: expert of highest weight per grasp; {len(mixed)} of "
            f"{len(found)} test scenes mix top experts"
        )
    else:
        only = ", ".join(n for n, c in zip(ensemble.names, counts, strict=True) if c)
        title = (
            f"{ensemble.kind} gate: in none of {len(found)} test scenes do grasps have different "
            f"top experts (top experts seen: {only or 'none'})"
        )
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out
