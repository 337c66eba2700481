"""``ecnn dataset ...``: inspect, convert and export grasp datasets."""

from __future__ import annotations

import argparse
from typing import Any

from ecnn.cli.common import add_command
from ecnn.data import FORMATS, dataset_info, open_dataset
from ecnn.data.cornell import write_missing_depth
from ecnn.data.export import export_cornell
from ecnn.data.jacquard import DEPTHS


def _open(args: argparse.Namespace):
    options: dict[str, Any] = {}
    if args.jacquard_depth is not None:
        options["depth"] = args.jacquard_depth
    if args.size is not None:
        options["size"] = args.size
    return open_dataset(args.path, args.format, **options)


def _completeness(c: dict[str, Any]) -> list[str]:
    """Text lines of an ecnn folder's completeness check (what is missing or left over)."""
    expected = "?" if c["scenes_expected"] is None else c["scenes_expected"]
    lines = [
        f"complete: {'yes' if c['complete'] else 'no'} "
        f"({c['scenes_present']} scenes present, {expected} expected)"
    ]
    for key, what in (
        ("scenes_missing", "expected scenes without a file"),
        ("not_in_manifest", "scene files not in the manifest yet"),
        ("files_missing", "manifest entries whose file is gone"),
        ("temp_files", "orphan temporary files"),
        ("checksum_mismatch", "scene files changed since written"),
    ):
        if c[key]:
            shown = ", ".join(c[key][:10]) + (" ..." if len(c[key]) > 10 else "")
            lines.append(f"incomplete: {len(c[key])} {what}: {shown}")
    return lines


def _info(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    doc = {"path": args.path, **dataset_info(_open(args)).to_dict()}
    lines = [f"{k}: {v}" for k, v in doc.items() if k not in ("errors", "completeness")]
    if doc["completeness"] is not None:
        lines += _completeness(doc["completeness"])
    lines += [f"error: {e}" for e in doc["errors"]]
    return doc, "\n".join(lines)


def _cornell_depth(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    report = write_missing_depth(args.dir)
    text = (
        f"wrote {len(report['written'])} depth files, {len(report['existing'])} existed, "
        f"{len(report['errors'])} errors"
    )
    return report, "\n".join([text, *(f"error: {e}" for e in report["errors"])])


def _export(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    report = export_cornell(_open(args), args.out).to_dict()
    text = (
        f"wrote {report['written']} samples to {report['out']}; "
        f"{len(report['skipped'])} skipped, {len(report['errors'])} failed to load"
    )
    lines = [text, *(f"skipped: {s}" for s in report["skipped"])]
    return report, "\n".join(lines + [f"error: {e}" for e in report["errors"]])


def _dataset_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", choices=sorted(FORMATS), help="dataset format (default: detect)")
    p.add_argument("--jacquard-depth", choices=DEPTHS, help="Jacquard depth (default: perfect)")
    p.add_argument("--size", type=int, help="Jacquard: resize views to SIZE x SIZE pixels")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``dataset`` command group."""
    group = sub.add_parser("dataset", help="inspect, convert and export datasets")
    cmds = group.add_subparsers(dest="dataset_command", required=True, metavar="COMMAND")
    p = add_command(cmds, "info", _info, "summarise a dataset folder (loads every sample)")
    p.add_argument("path", metavar="PATH")
    _dataset_options(p)
    p = add_command(cmds, "cornell-depth", _cornell_depth, "write missing Cornell d.tiff files")
    p.add_argument("dir", metavar="DIR")
    p = add_command(cmds, "export", _export, "export a dataset to another layout")
    p.add_argument("path", metavar="DIR")
    p.add_argument("--to", choices=["cornell"], required=True, help="target layout")
    p.add_argument("--out", required=True, help="output folder (new, or an earlier export)")
    _dataset_options(p)
