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
