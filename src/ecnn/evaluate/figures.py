"""Figures of an evaluation: accuracy bars with intervals (the paper's Fig. 3)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from ecnn.fileio import atomic_path

COLOURS = {"expert": "#7f8c8d", "combiner": "#2e86c1", "bound": "#d4ac0d"}


def accuracy_bars(result: dict[str, Any], path: str | Path) -> Path:
    """Bar chart of each expert's and combiner's accuracy with its 95 % interval (PNG)."""
    rows = result["rows"]
    names = list(rows)
    acc = [rows[n]["accuracy"] for n in names]
    values = [a["value"] for a in acc]
    err = [
        [v - a["low"] for v, a in zip(values, acc, strict=True)],
        [a["high"] - v for v, a in zip(values, acc, strict=True)],
    ]
    fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(names), 3.6), dpi=120)
    ax.bar(names, values, yerr=err, capsize=3, color=[COLOURS[rows[n]["kind"]] for n in names])
    ax.set_ylabel("accuracy (threshold 0.5)")
    ax.set_ylim(max(0.0, min(values) - 0.15), 1.0)
    ax.set_title(f"{result['grasps']} grasps, {result['scenes']} test scenes")
    ax.tick_params(axis="x", rotation=35)
    fig.tight_layout()
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out


def gate_weights(dataset: Any, ensemble: Any, path: str | Path, scenes: int = 3) -> Path:
    """A few scenes with their grasps coloured by the expert the gate trusts most (PNG).

    Each grasp is drawn as its closing axis; colour = the expert of highest weight, opacity =
    that weight.
    """
    picks = list(range(min(scenes, len(dataset))))
    fig, axes = plt.subplots(1, len(picks), figsize=(3.2 * len(picks), 3.6), dpi=120, squeeze=False)
    palette = plt.get_cmap("tab10")
    for ax, i in zip(axes[0], picks, strict=True):
        sample = dataset[i]
        grasps, _ = sample.labelled_grasps()
        ax.imshow(sample.rgb)
        ax.set_axis_off()
        ax.set_title(sample.scene_id, fontsize=8)
        if len(grasps) == 0:
            continue
        w = ensemble.score(sample, grasps).weights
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
    fig.suptitle(f"{ensemble.kind} gate: expert of highest weight per grasp", fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out
