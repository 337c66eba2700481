"""The cache's files: names, the manifest's structure, and the hashes that key and check entries
(see :mod:`ecnn.cache`)."""

from __future__ import annotations

import hashlib
import io
from typing import Any

import numpy as np

from ecnn.data.base import GraspDataset
from ecnn.grasp import GraspBatch

FORMAT = "ecnn-cache"
VERSION = 2
MANIFEST = "cache.json"
CHUNKS = "chunks"
ENTRY = {"scene": str, "chunk": str, "offset": int, "count": int, "grasps": str, "sha256": str}
"""The fields of a manifest entry and their types."""


def grasp_hash(grasps: GraspBatch) -> str:
    """A short hash of a scene's grasp array: a changed grasp set is never read from the cache."""
    return hashlib.sha256(np.ascontiguousarray(grasps.data[:, :5]).tobytes()).hexdigest()[:16]


def dataset_fingerprint(dataset: GraspDataset) -> str:
    """Hash of the dataset's scene ids and object ids (which dataset a cache is built for)."""
    h = hashlib.sha256()
    for sid, oid in zip(dataset.ids, dataset.object_ids, strict=True):
        h.update(f"{sid}\0{oid}\n".encode())
    return h.hexdigest()[:16]


def output_sha(outputs: np.ndarray) -> str:
    """SHA-256 of outputs as stored (float32 bytes): what a read is checked against."""
    return hashlib.sha256(np.ascontiguousarray(outputs, dtype=np.float32).tobytes()).hexdigest()


def npy_bytes(array: np.ndarray) -> bytes:
    """``array`` as float32 ``.npy`` bytes (a chunk file's content)."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array, dtype=np.float32), allow_pickle=False)
    return buf.getvalue()


def well_formed(manifest: dict[str, Any]) -> bool:
    """Whether a v2 manifest has the structure the cache reads (types, no path in names)."""
    try:
        return isinstance(manifest["dataset"]["fingerprint"], str) and all(
            isinstance(x["name"], str)
            and all(
                all(isinstance(e[k], t) for k, t in ENTRY.items())
                and e["offset"] >= 0
                and e["count"] >= 0
                and "/" not in e["chunk"]
                for e in x["outputs"].values()
            )
            for x in manifest["experts"].values()
        )
    except (KeyError, TypeError, AttributeError):
        return False


def chunks_used(experts: dict[str, dict[str, Any]]) -> set[str]:
    """The chunk files a manifest's ``experts`` point to."""
    return {e["chunk"] for x in experts.values() for e in x["outputs"].values()}
