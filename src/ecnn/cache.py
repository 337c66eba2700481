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

import functools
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
                    "root": str(Path(getattr(dataset, "root", ".")).resolve()),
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
        self,
        experts: Sequence[Scorer],
        progress: Callable[[Iterable], Iterable] = lambda it: it,
        ray_address: str | None = None,
        workers: int = 2,
    ) -> dict[str, int]:
        """Score every missing (expert, scene) pair; returns how many scenes each computed.

        With ``ray_address`` the scenes are scored as Ray tasks (:func:`ecnn.distributed.ray_map`);
        the experts are then rebuilt on the workers by name and weights
        (:func:`expert_ref`), and the dataset and weight files must be readable there at the
        same paths. Chunks are written here, as results arrive.
        """
        for e in experts:
            self.register(e.name, e.fingerprint)
        todo = sorted({i for e in experts for i in self.missing(e.fingerprint)})
        computed = {e.name: 0 for e in experts}
        if ray_address is None:
            results: Iterable[tuple[str, GraspBatch, dict[str, np.ndarray]]] = (
                _score_scene(self.dataset[i], experts, self._has_chunk) for i in todo
            )
        else:
            from ecnn.distributed import ray_map

            shared = ([expert_ref(e) for e in experts], str(self.manifest["dataset"]["root"]))
            results = ray_map(_score_remote, shared, todo, ray_address, workers)
        by_fp = {e.fingerprint: e.name for e in experts}
        for scene_id, grasps, outputs in progress(results):
            for fp, q in outputs.items():
                if fp not in by_fp:
                    raise CacheError(
                        f"a Ray worker built expert fingerprint {fp}, expected one "
                        f"of {sorted(by_fp)}: are the weights the same there?"
                    )
                if not self._has_chunk(fp, scene_id):
                    self.write(fp, scene_id, grasps, q)
                    computed[by_fp[fp]] += 1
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


def _score_scene(
    sample: Sample,
    experts: Sequence[Scorer],
    has_chunk: Callable[[str, str], bool] = lambda fp, sid: False,
) -> tuple[str, GraspBatch, dict[str, np.ndarray]]:
    grasps, _ = sample.labelled_grasps()
    outputs = {
        e.fingerprint: e.score(sample, grasps)
        for e in experts
        if not has_chunk(e.fingerprint, sample.scene_id)
    }
    return sample.scene_id, grasps, outputs


def expert_ref(expert: Any) -> tuple[str, str | None]:
    """(name, weights) that rebuild an expert elsewhere: a bundled tag, else the file path."""
    from ecnn.experts import bundled_weights

    w = expert.weights
    if w is None:
        return expert.name, None
    return expert.name, w.tag if w.tag in bundled_weights(expert.name) else str(w.file.resolve())


@functools.lru_cache(maxsize=4)
def _remote_experts(refs: tuple[tuple[str, str | None], ...]) -> list[Any]:
    from ecnn.experts import create

    return [create(name, weights=weights) for name, weights in refs]


def _score_remote(
    shared: tuple[list[tuple[str, str | None]], str], index: int
) -> tuple[str, GraspBatch, dict[str, np.ndarray]]:
    from ecnn.data import open_dataset

    refs, root = shared
    return _score_scene(open_dataset(root)[index], _remote_experts(tuple(refs)))
