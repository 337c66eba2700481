"""JSON Schemas (draft 2020-12) of what each ``ecnn`` command prints with ``--json``.

One file per command, ``<command>.json`` (``dataset-info.json`` for ``ecnn dataset info``).
Every schema has an ``$id`` under :data:`BASE`; the demo's schema refers to the evaluate and
trial schemas by relative ``$ref``, so validate it with all schemas registered (for example
``referencing.Registry().with_resources(...)`` over :func:`load` of every :func:`names`).
"""

from __future__ import annotations

import argparse
import json
from importlib.resources import files
from typing import Any

BASE = "https://ecnn.invalid/schemas/"
"""Base URI of the schemas' ``$id`` (a name, never fetched)."""


def names() -> list[str]:
    """The command names that have a schema, sorted."""
    return sorted(p.name[:-5] for p in files(__package__).iterdir() if p.name.endswith(".json"))


def load(name: str) -> dict[str, Any]:
    """The schema of command ``name`` (e.g. ``evaluate``, ``train-gate``)."""
    return json.loads(files(__package__).joinpath(f"{name}.json").read_text())


def command_name(args: argparse.Namespace) -> str:
    """The schema name of a parsed ``ecnn`` command line (``cache build`` -> ``cache-build``)."""
    sub = getattr(args, f"{args.command.replace('-', '_')}_command", None)
    return args.command if sub is None else f"{args.command}-{sub}"
