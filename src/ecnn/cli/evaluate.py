"""``ecnn evaluate``: accuracy of every expert and combiner on a test set."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ecnn.cli.common import add_command


def _evaluate(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    from ecnn.evaluate.figures import accuracy_bars
    from ecnn.evaluate.run import evaluate, table
    from ecnn.fileio import write_bytes, write_json

    result = evaluate(
        args.data, args.ensemble, cache=args.cache, rounds=args.rounds, seed=args.seed
    )
    text = table(result)
    if args.out:
        out = Path(args.out)
        write_json(out / "evaluation.json", result)
        write_bytes(out / "evaluation.md", (text + "\n").encode())
        result["figures"] = [str(accuracy_bars(result, out / "accuracy.png"))]
    return result, text


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``evaluate`` command."""
    p = add_command(
        sub,
        "evaluate",
        _evaluate,
        "accuracy, AUC, log loss, ECE of every expert and combiner on a test set",
    )
    p.add_argument("--data", required=True, help="test dataset folder (ecnn or Cornell)")
    p.add_argument(
        "--ensemble",
        required=True,
        action="append",
        help="ensemble file, or a folder of them (repeatable)",
    )
    p.add_argument("--cache", help="expert-output cache for --data (default: run the experts)")
    p.add_argument("--out", help="folder for evaluation.json, evaluation.md and figures")
    p.add_argument("--rounds", type=int, default=1000, help="bootstrap rounds (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
