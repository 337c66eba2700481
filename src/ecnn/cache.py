"""The expert-output cache: every expert's quality on every grasp of every scene, computed once.

Outputs are keyed by (expert fingerprint, scene id, grasp index). New weights or adapter settings
give a new fingerprint and so a recomputation, never a stale read. Layout::

    CACHE/cache.json                       format, version, dataset fingerprint, experts seen
    CACHE/<fingerprint>/chunks/<scene>.npy one float32 array per scene, written atomically
    CACHE/<fingerprint>/outputs.npy        all scenes concatenated (written by ``compact``)
    CACHE/<fingerprint>/index.json         scene -> [offset, count, grasp hash]

A build killed at any moment leaves complete chunk files only; opening the cache indexes them and
a rerun computes the rest. Reads are memory-mapped from ``outputs.npy`` (or from the chunks of a
cache that was not compacted yet).
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ecnn.data.base import GraspDataset
from ecnn.data.sample import Sample
from ecnn.errors import CacheError, DataError
from ecnn.fileio import read_json, write_bytes, write_json
from ecnn.grasp import GraspBatch

FORMAT = "ecnn-cache"
VERSION = 1


class Scorer(Protocol):
    """What the cache needs of an expert."""

    name: str

    @property
    def fingerprint(self) -> str: ...

    def score(self, observation: Sample, grasps: GraspBatch) -> np.ndarray: ...


def grasp_hash(grasps: GraspBatch) -> str:
    """A short hash of a scene's grasp array: a changed grasp set is never read from the cache."""
    return hashlib.sha256(np.ascontiguousarray(grasps.data[:, :5]).tobytes()).hexdigest()[:16]


def dataset_fingerprint(dataset: GraspDataset) -> str:
    """Hash of the dataset's scene ids and object ids (what a cache is built for)."""
    h = hashlib.sha256()
    for sid, oid in zip(dataset.ids, dataset.object_ids, strict=True):
        h.update(f"{sid}\0{oid}\n".encode())
    return h.hexdigest()[:16]


def _save_npy(path: Path, array: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array, dtype=np.float32), allow_pickle=False)
    write_bytes(path, buf.getvalue())


class ExpertCache:
    """A cache folder for one dataset (see the module docstring).

    Opening a folder made for another dataset raises :class:`CacheError` naming both.
    """

    def __init__(self, root: str | Path, dataset: GraspDataset):
        self.root = Path(root)
        self.dataset = dataset
        self.dataset_fp = dataset_fingerprint(dataset)
        manifest_path = self.root / "cache.json"
        if manifest_path.exists():
            self.manifest = read_json(manifest_path)
            if self.manifest.get("format") != FORMAT or self.manifest.get("version") != VERSION:
                raise CacheError(f"{manifest_path}: not an {FORMAT} v{VERSION} cache")
            if self.manifest["dataset"]["fingerprint"] != self.dataset_fp:
                raise CacheError(
                    f"{self.root} is a cache for dataset {self.manifest['dataset']['root']} "
                    f"(fingerprint {self.manifest['dataset']['fingerprint']}), not for "
                    f"{getattr(dataset, 'root', '?')} (fingerprint {self.dataset_fp})"
                )
        else:
            self.manifest = {
                "format": FORMAT,
                "version": VERSION,
                "experts": {},
                "dataset": {
                    "root": str(getattr(dataset, "root", "")),
                    "fingerprint": self.dataset_fp,
                    "scenes": len(dataset),
                },
            }
            write_json(manifest_path, self.manifest)
        self._index: dict[str, dict[str, list[Any]]] = {}

    # --- building ------------------------------------------------------------------------
    def missing(self, fingerprint: str) -> list[int]:
        """Dataset indices whose outputs for ``fingerprint`` are not cached yet."""
        index = self.index(fingerprint)
        return [i for i, sid in enumerate(self.dataset.ids) if sid not in index]

    def write(
        self, fingerprint: str, scene_id: str, grasps: GraspBatch, outputs: np.ndarray
    ) -> None:
        """Store one expert's outputs on one scene (atomically)."""
        outputs = np.asarray(outputs, dtype=np.float32).reshape(-1)
        if len(outputs) != len(grasps):
            raise CacheError(f"{len(outputs)} outputs for {len(grasps)} grasps in {scene_id}")
        chunk = self.root / fingerprint / "chunks" / f"{scene_id}.npy"
        meta = chunk.with_suffix(".hash")
        write_bytes(meta, grasp_hash(grasps).encode())
        _save_npy(chunk, outputs)
        self._index.pop(fingerprint, None)

    def register(self, name: str, fingerprint: str) -> None:
        """Record that ``fingerprint`` belongs to expert ``name`` (for ``cache info``)."""
        if self.manifest["experts"].get(fingerprint) != name:
            self.manifest["experts"][fingerprint] = name
            write_json(self.root / "cache.json", self.manifest)

    def build(
        self, experts: Sequence[Scorer], progress: Callable[[Iterable], Iterable] = lambda it: it
    ) -> dict[str, int]:
        """Score every missing (expert, scene) pair in this process; returns counts computed."""
        for e in experts:
            self.register(e.name, e.fingerprint)
        todo = sorted({i for e in experts for i in self.missing(e.fingerprint)})
        computed = {e.name: 0 for e in experts}
        for i in progress(todo):
            sample = self.dataset[i]
            grasps, _ = sample.labelled_grasps()
            for e in experts:
                if not self._has_chunk(e.fingerprint, sample.scene_id):
                    self.write(e.fingerprint, sample.scene_id, grasps, e.score(sample, grasps))
                    computed[e.name] += 1
        for e in experts:
            self.compact(e.fingerprint)
        return computed

    def _has_chunk(self, fingerprint: str, scene_id: str) -> bool:
        return (self.root / fingerprint / "chunks" / f"{scene_id}.npy").exists()

    def compact(self, fingerprint: str) -> None:
        """Concatenate the chunks into ``outputs.npy`` + ``index.json`` (atomically)."""
        folder = self.root / fingerprint
        index = self.index(fingerprint)
        order = [sid for sid in self.dataset.ids if sid in index]
        arrays = [self.get(fingerprint, sid) for sid in order]
        offsets = np.cumsum([0] + [len(a) for a in arrays])
        new_index = {
            sid: [int(offsets[k]), len(arrays[k]), index[sid][2]] for k, sid in enumerate(order)
        }
        _save_npy(folder / "outputs.npy", np.concatenate(arrays) if arrays else np.zeros(0))
        write_json(folder / "index.json", new_index)
        self._index.pop(fingerprint, None)

    # --- reading -------------------------------------------------------------------------
    def index(self, fingerprint: str) -> dict[str, list[Any]]:
        """scene id -> [offset or -1 for a chunk, count, grasp hash] for one fingerprint."""
        if fingerprint in self._index:
            return self._index[fingerprint]
        folder = self.root / fingerprint
        index: dict[str, list[Any]] = {}
        if (folder / "index.json").exists() and (folder / "outputs.npy").exists():
            index.update(read_json(folder / "index.json"))
        for chunk in (folder / "chunks").glob("*.npy"):
            sid = chunk.stem
            hash_file = chunk.with_suffix(".hash")
            if sid.startswith(".") or not hash_file.exists():
                continue
            if sid not in index:
                index[sid] = [-1, -1, hash_file.read_text()]
        self._index[fingerprint] = index
        return index

    def get(self, fingerprint: str, scene_id: str, grasps: GraspBatch | None = None) -> np.ndarray:
        """Cached outputs of one expert on one scene (memory-mapped, read-only).

        With ``grasps`` given, their hash must equal the one the outputs were computed for.
        """
        entry = self.index(fingerprint).get(scene_id)
        if entry is None:
            name = self.manifest["experts"].get(fingerprint, "?")
            raise CacheError(
                f"{self.root}: no outputs of expert {name} ({fingerprint}) for "
                f"scene {scene_id}; run `ecnn cache build`"
            )
        if grasps is not None and grasp_hash(grasps) != entry[2]:
            raise CacheError(
                f"{self.root}: scene {scene_id} has other grasps than the cached "
                f"ones (hash {grasp_hash(grasps)} != {entry[2]}); rebuild the cache"
            )
        folder = self.root / fingerprint
        try:
            if entry[0] >= 0:
                all_out = np.load(folder / "outputs.npy", mmap_mode="r", allow_pickle=False)
                return all_out[entry[0] : entry[0] + entry[1]]
            return np.load(folder / "chunks" / f"{scene_id}.npy", mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError) as e:
            raise DataError(f"unreadable cache file: {e}", folder) from e

    def outputs(
        self, fingerprints: Sequence[str], scene_id: str, grasps: GraspBatch | None = None
    ) -> np.ndarray:
        """``(N, n)`` outputs of several experts on one scene."""
        return np.stack([np.asarray(self.get(f, scene_id, grasps)) for f in fingerprints], axis=1)

    def info(self) -> dict[str, Any]:
        """What ``ecnn cache info`` reports."""
        experts = {}
        for fp, name in self.manifest["experts"].items():
            index = self.index(fp)
            experts[name] = {
                "fingerprint": fp,
                "scenes": len(index),
                "complete": len(index) == len(self.dataset),
            }
        return {"root": str(self.root), "dataset": self.manifest["dataset"], "experts": experts}
