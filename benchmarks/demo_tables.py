"""The README's demo tables from a finished demo: the deployment (mixed world) table with its
per-group and per-condition rows, gate usage and routing per condition, the control table, the
trials and the time per stage, as ``ecnn demo`` prints them.

    python benchmarks/demo_tables.py [--demo runs/demo/demo.json]

Prints Markdown (``--json``: the headline figures the README's targets name).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ecnn.demo import summary_text
from ecnn.fileio import read_json


def headline(result: dict[str, Any]) -> dict[str, Any]:
    """GrImECNN against the best expert and the fine-tuned baselines, trials, total time."""
    ev = result["evaluation"]
    rows = {r["name"]: r for r in ev["rows"]}
    best = ev["best_expert"]
    policies = result["trials"]["policies"]
    return {
        "best_expert": best,
        "accuracy": {n: rows[n]["accuracy"] for n in rows if rows[n]["kind"] != "oracle"},
        "grasp_image_vs_best_expert": [
            rows["grasp-image"]["vs_best_expert"],
            rows["grasp-image"]["vs_best_expert_ci"],
        ],
        "validation_pick": ev.get("validation_pick"),
        "trials": {p: f"{v['success']}/{v['trials']}" for p, v in policies.items()},
        "trials_vs_best_expert": {
            p: v.get("mcnemar_vs_best_expert") for p, v in policies.items() if p != best
        },
        "test_grasps": ev["grasps"],
        "total_s": result["stages"]["total_s"],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--demo", default="runs/demo/demo.json")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    result = read_json(args.demo)
    print(json.dumps(headline(result), indent=1) if args.json else summary_text(result))


if __name__ == "__main__":
    main()
