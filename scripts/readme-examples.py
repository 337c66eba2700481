#!/usr/bin/env python3
"""The README's shown command output, kept true: check it against the commands, or rewrite it.

A block of shown output is the fenced block right after a line ``<!-- output of the command
above -->``; its command is the fenced block before that line (``ecnn ...``, continued with
``\\``), run in-process from the project root. ``--write`` replaces each shown block with what
its command prints now (after new weights, say); without it, each is compared (numbers at the
precision the README shows) and the differences are printed, exit status 1.
Run: ``.venv/bin/python scripts/readme-examples.py [--write]``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MARKER = "<!-- output of the command above -->"
NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


@dataclass
class Example:
    """A shown command and its shown output: the output block's lines ``[start, stop)``."""

    command: list[str]
    shown: str
    start: int
    stop: int


def _block_before(lines: list[str], end: int) -> list[str]:
    """The fenced block that closes last before line ``end``."""
    close = next(i for i in range(end - 1, -1, -1) if lines[i].startswith("```"))
    open_ = next(i for i in range(close - 1, -1, -1) if lines[i].startswith("```"))
    return lines[open_ + 1 : close]


def examples(text: str) -> list[Example]:
    """Every shown command output of a README text."""
    lines = text.split("\n")
    found = []
    for i, line in enumerate(lines):
        if line.strip() != MARKER:
            continue
        command = " ".join(x.rstrip("\\").strip() for x in _block_before(lines, i))
        if not lines[i + 1].startswith("```"):
            raise ValueError(f"README line {i + 2}: the output block must follow {MARKER}")
        stop = next(k for k in range(i + 2, len(lines)) if lines[k].startswith("```"))
        found.append(Example(shlex.split(command), "\n".join(lines[i + 2 : stop]), i + 2, stop))
    return found


def run(command: list[str]) -> str:
    """What an ``ecnn`` command line prints on stdout, run in-process from the project root."""
    from ecnn.cli import main

    if command[0] != "ecnn":
        raise ValueError(f"only ecnn commands are run, not {command[0]!r}")
    out = io.StringIO()
    cwd = Path.cwd()
    os.chdir(ROOT)
    try:
        with contextlib.redirect_stdout(out):
            status = main(command[1:])
    finally:
        os.chdir(cwd)
    if status != 0:
        raise RuntimeError(f"{shlex.join(command)} exited with {status}")
    return out.getvalue().rstrip("\n")


def differences(shown: str, printed: str) -> list[str]:
    """Where the shown output differs from the printed: the text outside numbers must be equal,
    and each shown number must be the printed one rounded to the shown decimals."""
    diffs = []
    shown_lines, printed_lines = shown.split("\n"), printed.split("\n")
    if len(shown_lines) != len(printed_lines):
        diffs.append(f"{len(shown_lines)} lines shown, {len(printed_lines)} printed")
    for n, (a, b) in enumerate(zip(shown_lines, printed_lines, strict=False), 1):
        numbers_a, numbers_b = NUMBER.findall(a), NUMBER.findall(b)
        same_text = NUMBER.sub("#", a) == NUMBER.sub("#", b)
        same_numbers = len(numbers_a) == len(numbers_b) and all(
            _rounded(y, x) == x for x, y in zip(numbers_a, numbers_b, strict=True)
        )
        if not (same_text and same_numbers):
            diffs.append(f"line {n}:\n  shown   {a}\n  printed {b}")
    return diffs


def _rounded(printed: str, shown: str) -> str:
    """The printed number at the shown number's precision."""
    decimals = len(shown.split(".")[1]) if "." in shown else 0
    return f"{float(printed):.{decimals}f}"


def write(text: str) -> str:
    """The README text with every shown output replaced by what its command prints now."""
    lines = text.split("\n")
    for ex in reversed(examples(text)):
        lines[ex.start : ex.stop] = run(ex.command).split("\n")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="rewrite the shown output blocks")
    args = parser.parse_args()
    text = README.read_text()
    if args.write:
        from ecnn.fileio import atomic_path

        with atomic_path(README) as tmp:
            tmp.write_text(write(text))
        print(f"rewrote {len(examples(text))} output blocks of {README}")
        return 0
    failed = 0
    for ex in examples(text):
        diffs = differences(ex.shown, run(ex.command))
        failed += bool(diffs)
        print(f"{'STALE' if diffs else 'ok   '} {shlex.join(ex.command)}")
        for d in diffs:
            print(d)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
