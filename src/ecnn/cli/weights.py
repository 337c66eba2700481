"""``ecnn weights ...``: convert published weights to ecnn's safetensors + model card."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ecnn.cli.common import add_command
from ecnn.errors import ConfigError

ORIGIN = {
    "grconvnet": {
        "architecture": "GR-ConvNet v3 (Kumra et al., IROS 2020)",
        "origin": "published Cornell RGB-D weights of the GR-ConvNet authors "
        "(github.com/skumra/robotic-grasping), image-wise split",
        "licence": "BSD-3-Clause, Copyright (c) 2019 Sulabh Kumra, MABL, Rochester Institute of "
        "Technology; keep the licence notice with redistributed weights",
        "input": "224x224, channels depth then RGB; depth minus its mean clipped to [-1, 1], "
        "RGB / 255 minus its mean",
    },
    "ggcnn": {
        "architecture": "GG-CNN (Morrison et al., RSS 2018), the published four-head network",
        "origin": "a state-dict file of GG-CNN's published layout (github.com/dougsm/ggcnn)",
        "licence": "as the file's own (GG-CNN's code is BSD-3-Clause)",
        "input": "300x300 depth minus its mean clipped to [-1, 1]",
    },
    "ggcnn2": {
        "architecture": "GG-CNN2 (Morrison et al., IJRR 2019), the published four-head network",
        "origin": "a state-dict file of GG-CNN2's published layout (github.com/dougsm/ggcnn)",
        "licence": "as the file's own (GG-CNN's code is BSD-3-Clause)",
        "input": "300x300 depth minus its mean clipped to [-1, 1]",
    },
}


def _import(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    from ecnn.experts.published import read_grconvnet
    from ecnn.experts.registry import create, load_state, save_weights

    if args.network not in ORIGIN:
        raise ConfigError(f"network: expected one of {sorted(ORIGIN)}, not {args.network!r}")
    out = Path(args.out)
    if out.suffix != ".safetensors":
        raise ConfigError(f"--out: {out} must end in .safetensors")
    if args.network != "grconvnet":
        return _import_state_dict(args, out)
    published = read_grconvnet(args.path)
    # crop 224: the published input is a 224 crop at the camera's resolution, not a resize
    options = {
        "channels": published.channels,
        "dropout": published.dropout,
        "crop": 224,
        "bins": None,  # the published four heads
    }
    if published.in_channels != 4:
        raise ConfigError(f"{args.path}: {published.in_channels} input channels; ecnn's is RGB-D")
    expert = create("grconvnet", **options)
    load_state(expert.module, published.state_dict, str(args.path))
    card = {
        "options": options,
        **_provenance(args, published.source, published.sha256),
        "provenance": {"complete": True, "source": "published weights (Cornell grasp dataset)"},
    }
    weights = save_weights(expert, out, card)
    doc = {"out": str(out), "card": str(out.with_suffix(".json")), **weights.card}
    return doc, f"wrote {out} and its card (sha256 {weights.sha256[:12]})"


def _provenance(args: argparse.Namespace, source: str, sha256: str) -> dict[str, Any]:
    """The card fields every imported file gets: source, command, no simulator objects."""
    return {
        "source_file": source,
        "source_sha256": sha256,
        "command": f"ecnn weights import {args.network} {args.path} --out {args.out}",
        # trained on a public dataset by its authors: none of the simulator's objects
        "object_ids": {"train": [], "validation": []},
        "provenance": {"complete": True, "source": "published weights (a public grasp dataset)"},
        **ORIGIN[args.network],
    }


def _import_state_dict(args: argparse.Namespace, out: Path) -> tuple[dict[str, Any], str]:
    from ecnn.experts.published import read_state_dict
    from ecnn.experts.registry import create, load_state, save_weights

    published = read_state_dict(args.path, args.network)
    options = {"bins": None}  # the published four heads, read out as GG-CNN does
    expert = create(args.network, **options)
    load_state(expert.module, published.state_dict, str(args.path))
    card = {"options": options, **_provenance(args, published.source, published.sha256)}
    weights = save_weights(expert, out, card)
    doc = {"out": str(out), "card": str(out.with_suffix(".json")), **weights.card}
    return doc, f"wrote {out} and its card (sha256 {weights.sha256[:12]})"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``weights`` command group."""
    group = sub.add_parser("weights", help="import published network weights")
    cmds = group.add_subparsers(dest="weights_command", required=True, metavar="COMMAND")
    p = add_command(
        cmds, "import", _import, "convert a published weight file safely (no pickle code runs)"
    )
    p.add_argument("network", choices=sorted(ORIGIN), help="which published network")
    p.add_argument("path", help="the published weight file")
    p.add_argument("--out", required=True, help="output .safetensors (a .json card is beside it)")
