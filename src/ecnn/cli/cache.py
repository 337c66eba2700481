"""``ecnn cache ...``: build and inspect the fingerprinted expert-output cache."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ecnn.cache import COMMIT_S
from ecnn.cli.common import add_command

DEFAULT_EXPERTS = "ggcnn,ggcnn-rgb,gqcnn,grconvnet"


def experts_from_args(names: str, weights: str | None) -> list[Any]:
    """Experts named in ``--experts`` (comma-separated) with ``--weights`` (tag or default)."""
    from ecnn.experts import create

    tag = None if weights == "random" else weights
    return [create(n.strip(), weights=tag) for n in names.split(",") if n.strip()]


def _build(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    from tqdm import tqdm

    from ecnn.cache import ExpertCache
    from ecnn.data import open_dataset

    experts = experts_from_args(args.experts, args.weights)
    cache = ExpertCache(args.cache or Path(args.data) / "cache", open_dataset(args.data))
    todo = len({i for e in experts for i in cache.missing(e.fingerprint)})
    computed = cache.build(
        experts,
        lambda it: tqdm(it, total=todo, desc="cache", disable=None),
        ray_address=args.ray,
        workers=args.workers,
        commit_s=args.commit_every,
    )
    doc = {**cache.info(), "computed": computed}
    text = "\n".join(
        f"{name}: {v['scenes']} scenes cached ({computed.get(name, 0)} new)"
        for name, v in doc["experts"].items()
    )
    return doc, text


def _info(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    from ecnn.cache import ExpertCache
    from ecnn.data import open_dataset
    from ecnn.fileio import read_json

    data = args.data or read_json(Path(args.cache) / "cache.json")["dataset"]["root"]
    doc = ExpertCache(args.cache, open_dataset(data)).info()
    text = "\n".join(
        f"{name}: {v['scenes']} scenes, fingerprint {v['fingerprint'][:12]}, "
        f"{'complete' if v['complete'] else 'incomplete'}"
        + (f", {v['stale']} stale entries" if v["stale"] else "")
        for name, v in doc["experts"].items()
    )
    if doc["orphan_chunks"]:
        text += f"\n{doc['orphan_chunks']} orphan chunk files (removed by the next build)"
    return doc, text or "empty cache"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``cache`` command group."""
    group = sub.add_parser("cache", help="expert-output cache for gate training")
    cmds = group.add_subparsers(dest="cache_command", required=True, metavar="COMMAND")
    p = add_command(cmds, "build", _build, "score every grasp of every scene with each expert")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--cache", default=None, help="cache folder (default DATA/cache)")
    p.add_argument("--experts", default=DEFAULT_EXPERTS, help="comma-separated expert names")
    p.add_argument(
        "--weights",
        default="sim-v3",
        help="weights tag (or 'random' for random init) of every expert (sim-v3)",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="score as Ray tasks on this cluster ('local' starts one)",
    )
    p.add_argument("--workers", type=int, default=2, help="Ray tasks in flight / 2 (default 2)")
    p.add_argument(
        "--commit-every",
        type=float,
        default=COMMIT_S,
        metavar="SECONDS",
        help=f"commit what was computed this often (default {COMMIT_S:g}; 0: every scene)",
    )
    p = add_command(cmds, "info", _info, "what the cache holds")
    p.add_argument("--cache", required=True, help="cache folder")
    p.add_argument("--data", default=None, help="dataset folder (default: the one it was made for)")
