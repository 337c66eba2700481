"""The README's expert table: each bundled expert's source domain, its calibration on its own
validation objects (from its model card), and, given a demo run, its test accuracy, AUC and ECE
in the deployment and control domains and its own trial success (Panda arm).

    python benchmarks/expert_table.py [--demo runs/demo/demo.json] [--tag sim-v2]

Prints JSON (``--markdown`` for the table).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ecnn.experts.registry import DEFAULT_WEIGHTS, resolve_weights

EXPERTS = ("ggcnn", "ggcnn-rgb", "gqcnn", "grconvnet")


def source_text(source: dict[str, Any]) -> str:
    """One line naming a card's source domain."""
    text = (
        f"{source.get('sensor', '?')} depth, {source.get('appearance', '?')} appearance, "
        f"{source.get('label', '?')} labels, {source.get('objects', '?')}"
    )
    return text + (", from the published Cornell weights" if source.get("init") else "")


def card_figures(name: str, tag: str) -> dict[str, Any]:
    """Source, validation and calibration figures of one bundled expert's card."""
    card = resolve_weights(name, tag).card
    cal = card.get("calibration") or {}
    return {
        "source": card.get("source", {}),
        "label": card.get("data", {}).get("label"),
        "epochs": card.get("epochs"),
        "validation": card.get("validation"),
        "calibration": {
            k: cal.get(k)
            for k in (
                "ece_before",
                "ece_after",
                "balanced_accuracy_before",
                "balanced_accuracy_after",
                "auc",
                "grasps",
                "objects",
            )
        },
        "bytes": resolve_weights(name, tag).file.stat().st_size,
    }


def demo_figures(name: str, demo: dict[str, Any]) -> dict[str, Any]:
    """Test metrics of ``name`` in both domains and its trial success, from a demo's JSON."""
    out: dict[str, Any] = {}
    for domain, ev in (
        ("deployment", demo["evaluation"]),
        ("control", demo["control"]["evaluation"]),
    ):
        row = next(r for r in ev["rows"] if r["name"] == name)
        out[domain] = {k: row[k] for k in ("accuracy", "balanced_accuracy", "auc", "ece")}
    policy = demo["trials"]["policies"][name]
    out["trials"] = {"success": policy["success"], "trials": policy["trials"]}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", help="a demo run's demo.json")
    parser.add_argument("--tag", default=DEFAULT_WEIGHTS)
    parser.add_argument("--markdown", action="store_true")
    args = parser.parse_args()
    demo = json.loads(Path(args.demo).read_text()) if args.demo else None
    rows = {n: card_figures(n, args.tag) for n in EXPERTS}
    if demo:
        for n in EXPERTS:
            rows[n] |= demo_figures(n, demo)
    if not args.markdown:
        print(json.dumps(rows, indent=1, sort_keys=True))
        return
    print("| expert | source | ECE before → after (source validation) | balanced acc. "
          "(source) | AUC (source) | deployment test acc. / bal. acc. / AUC / ECE | "
          "own trials |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for n, r in rows.items():
        c = r["calibration"]
        dep = r.get("deployment")
        test = (f"{dep['accuracy']:.3f} / {dep['balanced_accuracy']:.3f} / {dep['auc']:.3f} / "
                f"{dep['ece']:.3f}") if dep else ""  # fmt: skip
        trials = f"{r['trials']['success']}/{r['trials']['trials']}" if dep else ""
        cal = f"{c['ece_before']:.3f} → {c['ece_after']:.3f}"
        source = f"{c['balanced_accuracy_after']:.3f} | {c['auc']:.3f}"
        print(f"| {n} | {source_text(r['source'])} | {cal} | {source} | {test} | {trials} |")


if __name__ == "__main__":
    main()
