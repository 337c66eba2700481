"""The evaluation's tables as Markdown: the accuracy table with its paired differences, gate
usage, and the per-condition scorecard (every row, gate usage, routing and diversity per
condition and group of conditions)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ecnn.evaluate.conditions import FIRST, in_order
from ecnn.evaluate.metrics import METRICS
from ecnn.evaluate.provenance import footnotes, mark
from ecnn.evaluate.run import ON_TEST


def _cell(value: float | None, ci: list[float] | None, signed: bool = False) -> str:
    if value is None:
        return ""
    text = f"{value:+.3f}" if signed else f"{value:.3f}"
    return text if ci is None else f"{text} [{ci[0]:.3f}, {ci[1]:.3f}]"


def table(result: dict[str, Any]) -> str:
    """The accuracy table as Markdown (value and 95 % interval per metric), the paired
    difference of each combiner against the best expert, and notes on the marks."""
    metrics = list(METRICS)
    head = [*metrics, "Δ accuracy vs best expert"]
    lines = ["| | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    best = result["best_expert"]
    on_test = result["best_expert_selected_on"] == ON_TEST
    for row in result["rows"]:
        name = mark(row)
        if row["name"] == best:
            name += " (best expert*)" if on_test else " (best expert)"
        elif row["kind"] == "oracle":
            name += " (calibrated)" if row["calibrated"] else " (uncalibrated)"
        cells = [_cell(row.get(m), row.get(f"{m}_ci")) for m in metrics]
        cells.append(_cell(row.get("vs_best_expert"), row.get("vs_best_expert_ci"), True))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    where = (
        "* picked on the test set (no ensemble card records validation accuracies): "
        "optimistic for the expert"
        if on_test
        else "picked on the gates' validation objects"
    )
    lines += ["", f"Best expert: {best}, {where}.", *footnotes(result["leak_guard"])]
    return "\n".join(lines)


def usage_table(result: dict[str, Any]) -> str:
    """Gate usage as Markdown: per expert mean weight and top-expert share, the share of tied
    grasps, mean entropy and the scenes that mix top experts."""
    names = result["experts"]
    head = [*names, "tied", "entropy (max)", "mixed scenes"]
    lines = [
        "| gate | " + " | ".join(head) + " |",
        "|---" * (len(head) + 1) + "|",
    ]
    for row in result["rows"]:
        u = row.get("gate_usage")
        if u is None:
            continue
        cells = [f"{u['mean_weight'][n]:.2f} ({u['top_share'][n]:.0%})" for n in names]
        cells += [
            f"{u['tied_share']:.0%}",
            f"{u['entropy']:.3f} ({u['entropy_max']:.3f})",
            f"{u['mixed_scenes']}/{u['scenes']}",
        ]
        lines.append(f"| {row['name']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _columns(result: dict[str, Any], parts: str = "conditions") -> list[tuple[str, dict[str, Any]]]:
    """``overall`` and the evaluation's ``parts`` (``conditions`` or ``groups``)."""
    return [("overall", result), *in_order(result.get(parts, {}))]


def _short(value: float | None, ci: list[float] | None, signed: bool = False) -> str:
    if value is None or not np.isfinite(value):
        return ""
    text = f"{value:+.3f}" if signed else f"{value:.3f}"
    return text if ci is None else f"{text} [{ci[0]:.2f}, {ci[1]:.2f}]"


def condition_table(
    result: dict[str, Any], key: str = "accuracy", parts: str = "conditions"
) -> str:
    """Markdown: every row's ``key`` (``accuracy`` or ``vs_best_expert``) and 95 % interval,
    overall and per condition (``parts="groups"``: per group); the header gives each column's
    grasps and scenes."""
    columns = _columns(result, parts)
    names = [r["name"] for r in result["rows"] if key in r]
    head = [f"{c} ({part['grasps']} grasps, {part['scenes']} scenes)" for c, part in columns]
    lines = ["| | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    cells_of = [{r["name"]: r for r in part["rows"]} for _, part in columns]
    signed = key != "accuracy"
    for name in names:
        cells = [
            _short(rows[name].get(key), rows[name].get(f"{key}_ci"), signed) if name in rows else ""
            for rows in cells_of
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def condition_usage_table(result: dict[str, Any]) -> str:
    """Markdown: per gate whose weights depend on the scene and per condition, the mean weight
    of each expert and the share on the RGB-using experts; the gates whose weights are the same
    in every condition (averaging, constant) are named below it."""
    names = result["experts"]
    route = result.get("routing") or {}
    weight = route.get("rgb_weight", {})
    varying = [g for g, w in weight.items() if max(w.values()) - min(w.values()) > 1e-6]
    head = ["gate", "condition", *names, "RGB-using experts"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"] if varying else []
    for gate in varying:
        for c, part in in_order(result["conditions"]):
            u = next((r["gate_usage"] for r in part["rows"] if r["name"] == gate), None)
            if u is None:
                continue
            cells = [f"{u['mean_weight'][n]:.2f}" for n in names]
            routed = route["routes_to_rgb"][gate].get(c)
            mark = " (routed)" if routed else ""
            lines.append(
                f"| {gate} | {c} | " + " | ".join(cells) + f" | {weight[gate][c]:.2f}{mark} |"
            )
    steady = [g for g in weight if g not in varying]
    if steady:
        lines += ["", f"The same weights in every condition: {', '.join(steady)}."]
    return "\n".join(lines).strip()


def routing_text(result: dict[str, Any], gate: str = "grasp-image") -> str:
    """One sentence: how much weight ``gate`` gives the RGB-using experts on transparent
    objects (or the depth-hostile condition present) against opaque ones."""
    route = result.get("routing") or {}
    w = route.get("rgb_weight", {}).get(gate)
    if not w or FIRST not in w or len(w) < 2:
        return ""
    target = "transparent" if "transparent" in w else next(c for c in w if c != FIRST)
    routed = route["routes_to_rgb"][gate][target]
    experts = ", ".join(route["rgb_experts"])
    return (
        f"On {target} scenes the {gate} gate gives the RGB-using experts ({experts}) "
        f"{w[target]:.2f} of its weight, against {w[FIRST]:.2f} on opaque ones: it "
        f"{'routes' if routed else 'does not route'} {target} objects to them."
    )


def diversity_text(result: dict[str, Any]) -> str:
    """Markdown: the share of grasps where the best expert is wrong and another right, overall
    and per condition."""
    lines = ["| | share [95 % interval] |", "|---|---|"]
    for c, part in [*_columns(result, "groups")[1:], *_columns(result)]:
        d = part.get("diversity")
        if d:
            lines.append(f"| {c} | {_short(d['share'], d['share_ci'])} |")
    return "\n".join(lines)


def scorecard_text(result: dict[str, Any]) -> str:
    """The per-condition part of an evaluation's printed text (empty with one condition)."""
    if len(result.get("conditions", {})) < 2:
        return ""
    parts = [
        "Accuracy per group of conditions (95 % interval over test objects):",
        condition_table(result, parts="groups") if result.get("groups") else "",
        "Accuracy per condition:",
        condition_table(result),
        "Δ accuracy vs the best expert per condition (paired, 95 % interval):",
        condition_table(result, "vs_best_expert"),
        "Gate usage per condition (mean weight per expert):",
        condition_usage_table(result),
        routing_text(result),
        "Diversity (best expert wrong, another right) per condition:",
        diversity_text(result),
    ]
    return "\n\n" + "\n\n".join(p for p in parts if p)
