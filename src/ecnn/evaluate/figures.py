"""Figures of an evaluation: accuracy bars with intervals (the paper's Fig. 3), the experts'
diversity per condition, gate usage."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ecnn.evaluate.conditions import condition_order, in_order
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
    return _save(fig, path)


def diversity_bars(result: dict[str, Any], path: str | Path) -> Path:
    """Bar chart of the diversity share (best expert wrong, another right) with its 95 %
    interval, overall and per scene condition (PNG)."""
    columns = [("overall", result), *in_order(result.get("conditions", {}))]
    names = [c for c, _ in columns]
    values = [part["diversity"]["share"] for _, part in columns]
    err = [
        [
            v - part["diversity"]["share_ci"][0]
            for v, (_, part) in zip(values, columns, strict=True)
        ],
        [
            part["diversity"]["share_ci"][1] - v
            for v, (_, part) in zip(values, columns, strict=True)
        ],
    ]
    fig, ax = plt.subplots(figsize=(1.4 + 0.8 * len(names), 3.4), dpi=120)
    ax.bar(names, values, yerr=err, capsize=3, color=["#2e86c1"] + ["#7f8c8d"] * (len(names) - 1))
    ax.set_ylabel("share of grasps")
    ax.set_ylim(0, min(1.0, max(values) + 0.15))
    ax.set_title(f"best expert ({result['best_expert']}) wrong, another expert right", fontsize=9)
    ax.tick_params(axis="x", rotation=35)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig: Any, path: str | Path) -> Path:
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out


def mixed_scenes(dataset: Any, ensemble: Any) -> tuple[list[tuple[int, int, str]], np.ndarray]:
    """Per scene with labelled grasps ``(index, number of distinct top experts, condition)``,
    and how often each expert is the top one over all grasps."""
    found, counts = [], np.zeros(len(ensemble.names), dtype=int)
    for i in range(len(dataset)):
        sample = dataset[i]
        grasps, _ = sample.labelled_grasps()
        w = gate_weights_of(ensemble, sample, grasps) if len(grasps) else None
        if w is None:
            continue
        top = top_experts(w)
        counts += np.bincount(top[top >= 0], minlength=len(counts))
        found.append((i, len(np.unique(top)), sample.condition))
    return found, counts


def _picks(found: list[tuple[int, int, str]], scenes: int) -> list[int]:
    """One scene per condition where there are several (the one mixing most top experts),
    else the ``scenes`` scenes mixing most."""
    by_mix = sorted(found, key=lambda s: -s[1])
    conditions = condition_order(c for _, _, c in found)
    if len(conditions) > 1:
        return [next(i for i, _, c in by_mix if c == want) for want in conditions]
    mixed = [s for s in by_mix if s[1] > 1]
    return [i for i, _, _ in (mixed or found)[:scenes]] or [0]


def gate_weights(dataset: Any, ensemble: Any, path: str | Path, scenes: int = 3) -> Path:
    """Test scenes with their grasps coloured by the expert the gate trusts most (PNG).

    Where the test scenes have several conditions, one scene of each (the one whose grasps have
    the most different top experts); otherwise the ``scenes`` scenes mixing most. Where every
    grasp of every scene has the same top expert, the title says so. Each grasp is drawn as its
    closing axis; colour = the expert of highest weight, opacity = that weight.
    """
    found, counts = mixed_scenes(dataset, ensemble)
    mixed = [s for s in found if s[1] > 1]
    picks = _picks(found, scenes)
    cols = min(len(picks), 5)
    rows = -(-len(picks) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.2 * cols, 3.4 * rows + 0.4), dpi=120, squeeze=False
    )
    palette = plt.get_cmap("tab10")
    for ax in axes.flat[len(picks) :]:
        ax.set_axis_off()
    for ax, i in zip(axes.flat, picks, strict=False):
        sample = dataset[i]
        grasps, _ = sample.labelled_grasps()
        ax.imshow(sample.rgb)
        ax.set_axis_off()
        ax.set_title(f"{sample.condition}: {sample.scene_id}", fontsize=8)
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
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    return _save(fig, path)
