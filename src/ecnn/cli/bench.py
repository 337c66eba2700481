"""``ecnn bench``: ensemble latency against its experts, and the cache's speed-up."""

from __future__ import annotations

import argparse
from typing import Any

from ecnn.cli.common import add_command


def _bench(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    from ecnn.bench import run

    doc = run(quick=not args.full, weights=args.weights)
    lines = []
    for n, row in doc["latency"].items():
        ratios = ", ".join(
            f"{k} {v['critical_path_ratio']:.2f}/{v['ensemble_over_slowest']:.2f}"
            for k, v in row["ensemble"].items()
        )
        lines.append(
            f"{n:>5} candidates: slowest expert {row['slowest_expert_ms']:.1f} ms; "
            f"critical-path/over-slowest ratio {ratios}"
        )
    speedups = ", ".join(
        f"{k} {doc['cache'][k]['cache_speedup']:.1f}x" for k in ("constant", "image", "grasp-image")
    )
    lines.append(f"cache speed-up of a gate-training epoch: {speedups}")
    return doc, "\n".join(lines)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` command."""
    p = add_command(sub, "bench", _bench, "time the ensemble against its experts (about 1 min)")
    p.add_argument("--full", action="store_true", help="the full size of benchmarks/ensemble.py")
    p.add_argument("--weights", default=None, help="expert weights tag (default random init)")
