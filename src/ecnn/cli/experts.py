"""``ecnn experts ...``: the registered grasp experts."""

from __future__ import annotations

import argparse
from typing import Any

from ecnn.cli.common import add_command


def describe(name: str) -> dict[str, Any]:
    """Name, inputs, parameter count, fingerprint (random init) and bundled weights of one."""
    from ecnn.experts import registry

    spec = registry.spec(name)
    expert = registry.create(name)
    bundled = [
        {
            "tag": tag,
            "file": w.file.name,
            "sha256": w.sha256,
            "fingerprint": registry.create(name, weights=w).fingerprint,
        }
        for tag, w in registry.bundled_weights(name).items()
    ]
    return {
        "name": name,
        "inputs": spec.inputs,
        "description": spec.description,
        "generative": expert.generative,
        "parameter_count": expert.parameter_count,
        "fingerprint": expert.fingerprint,
        "bundled_weights": bundled,
    }


def _list(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    from ecnn.experts import registry

    rows = [describe(name) for name in registry.available()]
    lines = [f"{'name':<12} {'inputs':<6} {'parameters':>10}  {'weights':<16} fingerprint"]
    for r in rows:
        tags = ",".join(b["tag"] for b in r["bundled_weights"]) or "-"
        lines.append(
            f"{r['name']:<12} {r['inputs']:<6} {r['parameter_count']:>10,}  {tags:<16} "
            f"{r['fingerprint'][:16]}"
        )
    return {"experts": rows}, "\n".join(lines)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``experts`` command group."""
    group = sub.add_parser("experts", help="list the grasp experts")
    cmds = group.add_subparsers(dest="experts_command", required=True, metavar="COMMAND")
    add_command(cmds, "list", _list, "list registered experts and their bundled weights")
