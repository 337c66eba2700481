"""``ecnn dataset ...``: inspect, convert and export grasp datasets."""

from __future__ import annotations

import argparse
from typing import Any

from ecnn.cli.common import add_command
from ecnn.data.store import SceneStore


def _info(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    store = SceneStore(args.path)
    doc = {"format": store.format, "samples": len(store)}
    return doc, "\n".join(f"{k}: {v}" for k, v in doc.items())


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``dataset`` command group."""
    group = sub.add_parser("dataset", help="inspect, convert and export datasets")
    cmds = group.add_subparsers(dest="dataset_command", required=True, metavar="COMMAND")
    p = add_command(cmds, "info", _info, "summarise a dataset folder")
    p.add_argument("path")
