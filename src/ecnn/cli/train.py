"""``ecnn train ...``: train an expert (single process, or under ``torchrun`` with DDP)."""

from __future__ import annotations

import argparse
import os
import shlex
from typing import Any

from ecnn.cli.common import add_command
from ecnn.sim.analytic import ROBUST_THRESHOLD
from ecnn.train.examples import LABELS
from ecnn.train.experts import SPECS, TrainConfig, train_expert

OPTIONAL = (
    "epochs", "seed", "batch_size", "lr", "patience", "val_fraction", "size", "label",
    "threshold", "objects", "max_scenes", "init",
)  # fmt: skip
"""Arguments that default to TrainConfig's values when not given."""


def _given(args: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(args, k) for k in OPTIONAL if getattr(args, k) is not None}


def _command(args: argparse.Namespace) -> str:
    parts = ["ecnn", "train", "expert", args.name, "--data", args.data, "--out", args.out]
    for key, value in _given(args).items():
        parts += [f"--{key.replace('_', '-')}", str(value)]
    if args.no_augment:
        parts.append("--no-augment")
    return shlex.join(parts)


def _expert(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    config = TrainConfig(
        expert=args.name,
        data=args.data,
        out=args.out,
        augment=not args.no_augment,
        resume=args.resume,
        device=args.device,
        command=_command(args),
        **_given(args),
    )
    card = train_expert(config)
    if int(os.environ.get("RANK", "0")) != 0:
        args.json = False  # under torchrun only rank 0 prints the result
        return card, ""
    best = card["validation"] or {}
    metrics = ", ".join(f"{k} {v:.4f}" for k, v in best.items() if k != "score")
    text = (
        f"wrote {args.out}: {args.name}, {card['epochs']['run']} epochs "
        f"(best {card['epochs']['best']}), validation {metrics}"
    )
    return card, text


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``train`` command group."""
    group = sub.add_parser("train", help="train experts")
    cmds = group.add_subparsers(dest="train_command", required=True, metavar="COMMAND")
    p = add_command(
        cmds,
        "expert",
        _expert,
        "train one expert; under torchrun it runs distributed (DistributedDataParallel)",
    )
    p.add_argument("name", choices=sorted(SPECS), help="which expert")
    p.add_argument("--data", required=True, help="dataset folder (ecnn scenes, Cornell, Jacquard)")
    p.add_argument("--out", required=True, help="output .safetensors (card .json beside it)")
    p.add_argument("--epochs", type=int, help="most epochs (default 30)")
    p.add_argument("--seed", type=int, help="seed of init, split, order, augmentation (default 0)")
    p.add_argument("--batch-size", type=int, help="global batch size (default 8)")
    p.add_argument("--lr", type=float, help="Adam learning rate (default 1e-3)")
    p.add_argument("--patience", type=int, help="stop after this many epochs without gain (5)")
    p.add_argument("--val-fraction", type=float, help="share of objects for validation (0.1)")
    p.add_argument("--size", type=int, help="network input size (default: the expert's)")
    p.add_argument("--label", choices=LABELS, help="GQ-CNN label domain (default analytic)")
    p.add_argument(
        "--threshold", type=float, help=f"analytic quality threshold (default {ROBUST_THRESHOLD})"
    )
    p.add_argument("--objects", help="only these objects, e.g. expert-train-analytic, random:0-99")
    p.add_argument("--max-scenes", type=int, help="use at most this many training scenes")
    p.add_argument("--init", help="start from this model file (e.g. imported weights)")
    p.add_argument("--no-augment", action="store_true", help="no rotation/zoom/flip augmentation")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the checkpoint beside --out (OUT with suffix .ckpt)",
    )
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
