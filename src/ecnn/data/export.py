"""Export of any GraspDataset to the Cornell layout, for the GG-CNN and GR-ConvNet scripts.

For sample ``k`` (dataset order) it writes ``FF/pcdNNNNr.png``, ``FF/pcdNNNNd.tiff`` (float32
metres), ``FF/pcdNNNNcpos.txt`` and ``FF/pcdNNNNcneg.txt`` (4 lines ``x y`` per rectangle), with
``NNNN = k`` (at least 4 digits) and folder ``FF = k // 100`` as in Cornell (those scripts look
for ``*/pcd*cpos.txt`` one folder down), plus ``export.json`` mapping each file to the source's
id and object id. Rectangles are the sample's own; a sample with labelled grasps and no
rectangles gets its SUCCESS grasps as positives and FAILURE grasps as negatives. Samples with no
positive rectangle (which those scripts cannot crop or train on) and samples that fail to load
are not written and are listed in the report. Exporting again into the same folder replaces
that export; any other non-empty folder is refused. Every file is written atomically and the
bytes depend only on the input (no timestamps), so the same dataset exports to the same bytes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ecnn.data.base import GraspDataset
from ecnn.data.images import write_depth_tiff, write_png
from ecnn.data.sample import FAILURE, SUCCESS, Sample
from ecnn.errors import DataError
from ecnn.fileio import read_json, write_bytes, write_json

INDEX = "export.json"
SUFFIXES = ("r.png", "d.tiff", "cpos.txt", "cneg.txt")


def _previous_files(out: Path) -> set[str]:
    """Sample names of an earlier export in ``out``; any other non-empty folder is refused."""
    if out.exists() and not out.is_dir():
        raise DataError("output path exists and is not a folder", out)
    if not out.exists() or not any(out.iterdir()):
        return set()
    if not (out / INDEX).is_file():
        raise DataError(f"output folder is not empty and holds no {INDEX}; use a new one", out)
    return {entry["file"] for entry in read_json(out / INDEX).get("samples", [])}


@dataclass
class ExportReport:
    """What an export wrote and what it left out, with the reason."""

    out: str
    written: int = 0
    skipped: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def rectangles_of(sample: Sample) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative ``(P, 4, 2)`` rectangles: the sample's own when it has any, else
    those of its SUCCESS and FAILURE grasps.
    """
    pos, neg = sample.rectangles("positives"), sample.rectangles("negatives")
    if len(pos) or len(neg) or sample.grasps is None or sample.labels is None:
        return pos, neg
    rect = sample.grasps.rectangles()
    return rect[sample.labels == SUCCESS], rect[sample.labels == FAILURE]


def rectangles_text(rectangles: np.ndarray) -> str:
    """Cornell label text: four ``x y`` lines per rectangle, 3 decimals."""
    points = np.asarray(rectangles, dtype=np.float64).reshape(-1, 2)
    return "".join(f"{x:.3f} {y:.3f}\n" for x, y in points)


def export_cornell(dataset: GraspDataset, out: str | Path) -> ExportReport:
    """Write ``dataset`` into folder ``out`` in the Cornell layout (see the module docstring)."""
    out = Path(out)
    previous = _previous_files(out)
    report = ExportReport(str(out))
    digits = max(4, len(str(max(len(dataset) - 1, 0))))
    index = []
    for k in range(len(dataset)):
        sid = dataset.ids[k]
        try:
            sample = dataset[k]
        except DataError as e:
            report.errors.append(str(e))
            continue
        pos, neg = rectangles_of(sample)
        if len(pos) == 0:
            report.skipped.append(f"{sid}: no positive grasp")
            continue
        stem = out / f"{k // 100:02d}" / f"pcd{k:0{digits}d}"
        write_png(f"{stem}r.png", sample.rgb)
        write_depth_tiff(f"{stem}d.tiff", sample.depth)
        write_bytes(f"{stem}cpos.txt", rectangles_text(pos).encode())
        write_bytes(f"{stem}cneg.txt", rectangles_text(neg).encode())
        name = stem.relative_to(out).as_posix()
        index.append({"file": name, "id": sid, "object_id": sample.object_id})
        report.written += 1
    write_json(out / INDEX, {"format": "cornell", "source": dataset.format, "samples": index})
    for name in previous - {entry["file"] for entry in index}:
        for suffix in SUFFIXES:
            (out / f"{name}{suffix}").unlink(missing_ok=True)
    return report
