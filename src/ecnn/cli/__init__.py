"""The ``ecnn`` command line. Each command group lives in its own module with a ``register``.

Every command takes ``--json`` and then prints exactly one JSON document on stdout; logs and
progress go to stderr. Errors from bad input exit with status 2 and one line naming the cause.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from ecnn.allocator import keep_freed_memory
from ecnn.cli import (
    bench,
    cache,
    dataset,
    demo,
    evaluate,
    experts,
    predict,
    serve,
    sim,
    train,
    trial,
    weights,
)
from ecnn.cli.common import run_command
from ecnn.errors import EcnnError

GROUPS = (
    demo,
    dataset,
    sim,
    experts,
    weights,
    train,
    cache,
    evaluate,
    trial,
    predict,
    serve,
    bench,
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (all command groups registered)."""
    parser = argparse.ArgumentParser(
        prog="ecnn", description="Ensembles of grasp networks for planar grasp quality."
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ecnn`` console script."""
    args = build_parser().parse_args(argv)
    keep_freed_memory()
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        return run_command(args)
    except EcnnError as e:
        print(f"ecnn: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "ecnn: interrupted; what was written is complete and a rerun continues", file=sys.stderr
        )
        return 130
