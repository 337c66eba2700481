"""Shared pieces of the command line: ``--json`` output and command dispatch."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

Handler = Callable[[argparse.Namespace], tuple[dict[str, Any], str]]


def add_command(
    sub: argparse._SubParsersAction, name: str, handler: Handler, help: str
) -> argparse.ArgumentParser:
    """Add a subcommand with ``--json`` whose ``handler`` returns (JSON document, text)."""
    parser = sub.add_parser(name, help=help, description=help)
    parser.add_argument(
        "--json", action="store_true", help="print exactly one JSON document on stdout"
    )
    parser.set_defaults(handler=handler)
    return parser


def run_command(args: argparse.Namespace) -> int:
    """Run the chosen handler and print its result as JSON or as text."""
    document, text = args.handler(args)
    if getattr(args, "json", False):
        json.dump(document, sys.stdout, indent=1, sort_keys=True, default=str)
        sys.stdout.write("\n")
    elif text:
        print(text)
    return 0
