"""The scorecard per scene condition: every row on each condition's grasps, how each gate
routes the conditions to the experts, and the tables that show both.

A scene's condition (:attr:`~ecnn.data.sample.Sample.condition`: ``opaque``, or the material
or light the simulator drew for it) says which input the sensors spoil: depth on transparent,
black or mirror-like objects, RGB under dim, coloured or harsh light and on a textured table.
An ensemble can only beat its best expert where the experts fail in different places, so the
overall figure is reported beside each condition's.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from ecnn.experts.base import Expert
from ecnn.sim.conditions import CONDITIONS, GROUPS

FIRST = "opaque"
"""The condition the experts' sources show."""
MAJORITY = 0.5
"""A gate routes a condition to the RGB-using experts when they get more than this weight."""


def condition_order(names: Iterable[str]) -> list[str]:
    """The conditions present, in the simulator's order (``opaque``, the depth-hostile, the
    RGB-hostile conditions), unknown names last by name."""
    known = {c: k for k, c in enumerate(CONDITIONS)}
    return sorted(set(names), key=lambda c: (known.get(c, len(known)), c))


def group_of(condition: str) -> str:
    """The group of a condition (``opaque``, ``depth-hostile``, ``rgb-hostile``; ``other``)."""
    return next((g for g, members in GROUPS.items() if condition in members), "other")


def by_condition(
    condition: np.ndarray,
    scene: np.ndarray,
    objects: np.ndarray,
    y: np.ndarray,
    rows: Callable[[np.ndarray], list[dict[str, Any]]],
    spread: Callable[[np.ndarray], dict[str, Any]],
    order: Sequence[str] | None = None,
) -> dict[str, dict[str, Any]]:
    """Per condition (per-grasp ``condition``; in ``order``, default :func:`condition_order`)
    its counts, ``rows(where)`` and the experts' diversity ``spread(where)`` on its grasps."""
    out = {}
    present = set(condition.tolist())
    for c in [c for c in order if c in present] if order else condition_order(present):
        where = condition == c
        out[c] = {
            "grasps": int(where.sum()),
            "scenes": len(np.unique(scene[where])),
            "objects": len(np.unique(objects[where])),
            "positives": int((y[where] == 1).sum()),
            "rows": rows(where),
            "diversity": spread(where),
        }
    return out


def by_group(condition: np.ndarray, *args: Any, **kwargs: Any) -> dict[str, dict[str, Any]]:
    """:func:`by_condition` over the groups of :data:`~ecnn.sim.conditions.GROUPS` (empty
    where all grasps are of one group)."""
    groups = np.asarray([group_of(c) for c in condition.tolist()])
    if len(set(groups.tolist())) < 2:
        return {}
    return by_condition(groups, *args, order=[*GROUPS, "other"], **kwargs)


def rgb_experts(experts: Sequence[Expert]) -> list[str]:
    """The experts that read the RGB image (alone or beside depth)."""
    return [e.name for e in experts if e.inputs in ("rgb", "rgbd")]


def routing(conditions: dict[str, dict[str, Any]], rgb: list[str]) -> dict[str, Any]:
    """Per gated combiner and condition the mean weight on the RGB-using experts ``rgb``
    (``rgb_weight``), and whether the gate routes each condition to them: they get more than
    :data:`MAJORITY` of the weight there and more than on opaque scenes (``routes_to_rgb``;
    opaque itself is left out)."""
    weight: dict[str, dict[str, float]] = {}
    for c, part in conditions.items():
        for r in part["rows"]:
            u = r.get("gate_usage")
            if u is not None:
                weight.setdefault(r["name"], {})[c] = float(sum(u["mean_weight"][n] for n in rgb))
    routes = {
        name: {c: bool(v > MAJORITY and v > w.get(FIRST, 0.0)) for c, v in w.items() if c != FIRST}
        for name, w in weight.items()
    }
    return {"rgb_experts": rgb, "rgb_weight": weight, "routes_to_rgb": routes}


def _columns(result: dict[str, Any], parts: str = "conditions") -> list[tuple[str, dict[str, Any]]]:
    """``overall`` and the evaluation's ``parts`` (``conditions`` or ``groups``)."""
    return [("overall", result), *result.get(parts, {}).items()]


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
    varying = [
        g for g, w in weight.items() if len(w) > 1 and max(w.values()) - min(w.values()) > 0.01
    ]
    head = ["gate", "condition", *names, "RGB-using experts"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for gate in varying:
        for c, part in result["conditions"].items():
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
    return "\n".join(lines)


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
