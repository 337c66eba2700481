"""The expert-output cache: every expert's quality on every grasp of every scene, computed once.

Outputs are keyed by content: (expert fingerprint, SHA-256 of the scene's files). New weights,
adapter settings or adapter code give a new fingerprint, and a re-rendered or re-processed
scene another hash, so a changed input is a miss and never a stale read. Layout::

    CACHE/cache.json           the one commit point: format, version, dataset, and per expert
                               fingerprint {"name", "outputs": {scene hash: entry}}
    CACHE/chunks/<sha256>.npy  immutable float32 arrays named by the SHA-256 of their bytes

An entry is ``{"scene", "chunk", "offset", "count", "grasps", "sha256"}``: the scene id, the
chunk file, where the scene's outputs lie in it, the hash of the grasps they score and the
SHA-256 of the outputs' bytes. A build writes a new chunk, then renames ``cache.json`` over the
old one, so a build killed at any moment leaves the last committed cache, complete, and orphan
chunks at worst; a rerun computes the rest. At the end a build compacts the cache into one chunk
in a canonical order (experts by fingerprint, scenes in dataset order), so an interrupted and
resumed build ends byte-identical to an uninterrupted one.

:meth:`ExpertCache.get` checks the length and SHA-256 of what it reads and raises
:class:`CacheError` on a mismatch; :meth:`ExpertCache.build` drops such entries first and
recomputes them. One builder at a time (:class:`~ecnn.fileio.FolderLock`); readers need no lock.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ecnn.cache.layout import (
    CHUNKS,
    FORMAT,
    MANIFEST,
    VERSION,
    chunks_used,
    dataset_fingerprint,
    grasp_hash,
    npy_bytes,
    output_sha,
    well_formed,
)
from ecnn.cache.scoring import Scorer, expert_ref, score_remote, score_scene
from ecnn.data.base import GraspDataset
from ecnn.errors import CacheError
from ecnn.fileio import FolderLock, read_json, temp_files, write_bytes, write_json
from ecnn.grasp import GraspBatch

__all__ = [
    "COMMIT_S",
    "ExpertCache",
    "Scorer",
    "dataset_fingerprint",
    "expert_ref",
    "grasp_hash",
]

COMMIT_S = 2.0
"""By default a build commits what it computed every this many seconds, and at its end."""


class ExpertCache:
    """A cache folder for one dataset (see the module docstring).

    Opening a folder made for another dataset (other scene or object ids) raises
    :class:`CacheError` naming both; nothing is written before :meth:`build`.
    """

    def __init__(self, root: str | Path, dataset: GraspDataset):
        self.root = Path(root)
        self.dataset = dataset
        self.dataset_fp = dataset_fingerprint(dataset)
        self._positions = {sid: i for i, sid in enumerate(dataset.ids)}
        self._hashes: list[str | None] = [None] * len(dataset)
        self._chunks: dict[str, np.ndarray] = {}
        self.manifest = self._read_manifest()

    def _read_manifest(self) -> dict[str, Any]:
        path = self.root / MANIFEST
        if not path.exists():
            return {
                "format": FORMAT,
                "version": VERSION,
                "experts": {},
                "dataset": {
                    "root": str(Path(getattr(self.dataset, "root", ".")).resolve()),
                    "fingerprint": self.dataset_fp,
                    "scenes": len(self.dataset),
                },
            }
        manifest = read_json(path)
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise CacheError(f"{path}: not an {FORMAT} manifest")
        if manifest.get("version") == VERSION and not well_formed(manifest):
            raise CacheError(f"{path}: malformed manifest; delete {self.root} and rebuild")
        if manifest.get("version") != VERSION:
            raise CacheError(
                f"{path}: an {FORMAT} v{manifest.get('version')} cache; this ecnn reads v{VERSION} "
                f"(older caches are keyed on scene ids and can be stale): delete {self.root} "
                "and run `ecnn cache build`"
            )
        if manifest["dataset"]["fingerprint"] != self.dataset_fp:
            raise CacheError(
                f"{self.root} is a cache for dataset {manifest['dataset']['root']} "
                f"(fingerprint {manifest['dataset']['fingerprint']}), not for "
                f"{getattr(self.dataset, 'root', '?')} (fingerprint {self.dataset_fp})"
            )
        return manifest

    # --- keys ------------------------------------------------------------------------------
    def scene_hash(self, index: int) -> str:
        """The content key of dataset sample ``index`` (:meth:`GraspDataset.content_hash`)."""
        key = self._hashes[index]
        if key is None:
            try:
                key = self._hashes[index] = self.dataset.content_hash(index)
            except NotImplementedError as e:
                raise CacheError(f"cannot key a cache on this dataset: {e}") from e
        return key

    def _outputs(self, fingerprint: str) -> dict[str, dict[str, Any]]:
        return self.manifest["experts"].get(fingerprint, {}).get("outputs", {})

    def _entry(self, fingerprint: str, scene_id: str) -> dict[str, Any] | None:
        if scene_id not in self._positions:
            raise CacheError(f"{self.root}: scene {scene_id} is not in the dataset")
        return self._outputs(fingerprint).get(self.scene_hash(self._positions[scene_id]))

    def missing(self, fingerprint: str) -> list[int]:
        """Dataset indices whose outputs for ``fingerprint`` are not cached (for their content)."""
        return [i for i in range(len(self.dataset)) if self._lacks(fingerprint, i)]

    # --- reading ---------------------------------------------------------------------------
    def _chunk(self, name: str) -> np.ndarray:
        if name not in self._chunks:
            path = self.root / CHUNKS / name
            try:
                self._chunks[name] = np.load(path, mmap_mode="r", allow_pickle=False)
            except (OSError, ValueError, EOFError) as e:
                raise CacheError(
                    f"{path}: unreadable cache chunk ({e}); run `ecnn cache build`"
                ) from e
        return self._chunks[name]

    def _read(self, entry: dict[str, Any]) -> np.ndarray:
        """The outputs an entry points to, after checking their length and SHA-256."""
        chunk = self._chunk(entry["chunk"])
        out = chunk[entry["offset"] : entry["offset"] + entry["count"]]
        if chunk.ndim != 1 or len(out) != entry["count"] or output_sha(out) != entry["sha256"]:
            raise CacheError(
                f"{self.root / CHUNKS / entry['chunk']}: outputs of scene {entry['scene']} fail "
                f"their length or SHA-256 check (a damaged file); run `ecnn cache build`"
            )
        return out

    def get(self, fingerprint: str, scene_id: str, grasps: GraspBatch | None = None) -> np.ndarray:
        """Cached outputs of one expert on one scene (memory-mapped, read-only, verified).

        With ``grasps`` given, their hash must equal the one the outputs were computed for.
        """
        entry = self._entry(fingerprint, scene_id)
        if entry is None:
            name = self.manifest["experts"].get(fingerprint, {}).get("name", "?")
            changed = any(e["scene"] == scene_id for e in self._outputs(fingerprint).values())
            raise CacheError(
                f"{self.root}: no outputs of expert {name} ({fingerprint[:12]}) for scene "
                f"{scene_id}{' as its files are now (they changed)' if changed else ''}; "
                "run `ecnn cache build`"
            )
        if grasps is not None and grasp_hash(grasps) != entry["grasps"]:
            raise CacheError(
                f"{self.root}: scene {scene_id} has other grasps than the cached "
                f"ones (hash {grasp_hash(grasps)} != {entry['grasps']}); rebuild the cache"
            )
        return self._read(entry)

    def outputs(
        self, fingerprints: Sequence[str], scene_id: str, grasps: GraspBatch | None = None
    ) -> np.ndarray:
        """``(N, n)`` outputs of several experts on one scene."""
        return np.stack([np.asarray(self.get(f, scene_id, grasps)) for f in fingerprints], axis=1)

    def verify(self) -> list[tuple[str, str]]:
        """(fingerprint, scene hash) of every entry whose outputs fail their checks."""
        bad = []
        for fp, expert in self.manifest["experts"].items():
            for key, entry in expert["outputs"].items():
                try:
                    self._read(entry)
                except CacheError:
                    bad.append((fp, key))
        return bad

    def info(self) -> dict[str, Any]:
        """What ``ecnn cache info`` reports."""
        keys = {self.scene_hash(i) for i in range(len(self.dataset))}
        experts = {}
        for fp, expert in self.manifest["experts"].items():
            cached = sum(k in expert["outputs"] for k in keys)
            experts[expert["name"]] = {
                "fingerprint": fp,
                "scenes": cached,
                "complete": cached == len(keys),
                "stale": len(expert["outputs"]) - cached,
            }
        chunks = sorted(p.name for p in (self.root / CHUNKS).glob("*.npy"))
        used = chunks_used(self.manifest["experts"])
        return {
            "root": str(self.root),
            "dataset": self.manifest["dataset"],
            "experts": experts,
            "chunks": len(chunks),
            "orphan_chunks": sum(c not in used for c in chunks),
        }

    # --- building --------------------------------------------------------------------------
    def build(
        self,
        experts: Sequence[Scorer],
        progress: Callable[[Iterable], Iterable] = lambda it: it,
        ray_address: str | None = None,
        workers: int = 2,
        commit_s: float = COMMIT_S,
    ) -> dict[str, int]:
        """Score every missing (expert, scene) pair; returns how many scenes each computed.

        Entries that fail their checks are dropped and recomputed; results are committed every
        ``commit_s`` seconds (0: after every scene) and at the end. With ``ray_address`` the
        scenes are scored as Ray tasks (:func:`ecnn.distributed.ray_map`); the experts are then
        rebuilt on the workers by name and weights (:func:`expert_ref`), and the dataset and
        weight files must be readable there at the same paths. Results are committed here.
        """
        self.root.mkdir(parents=True, exist_ok=True)
        with FolderLock(self.root):
            self._reload()
            for e in experts:
                self.manifest["experts"].setdefault(e.fingerprint, {"outputs": {}})
                self.manifest["experts"][e.fingerprint]["name"] = e.name
            computed = self._score_missing(experts, progress, ray_address, workers, commit_s)
            self._compact()
        return computed

    def _score_missing(
        self,
        experts: Sequence[Scorer],
        progress: Callable[[Iterable], Iterable],
        ray_address: str | None,
        workers: int,
        commit_s: float,
    ) -> dict[str, int]:
        todo = sorted({i for e in experts for i in self.missing(e.fingerprint)})
        if ray_address is None:
            results: Iterable[tuple[str, GraspBatch, dict[str, np.ndarray]]] = (
                score_scene(self.dataset[i], [e for e in experts if self._lacks(e.fingerprint, i)])
                for i in todo
            )
        else:
            from ecnn.distributed import ray_map

            shared = ([expert_ref(e) for e in experts], str(self.manifest["dataset"]["root"]))
            results = ray_map(score_remote, shared, todo, ray_address, workers)
        by_fp = {e.fingerprint: e.name for e in experts}
        computed = {e.name: 0 for e in experts}
        pending: list[tuple[str, int, GraspBatch, np.ndarray]] = []
        last = time.monotonic()
        for scene_id, grasps, outputs in progress(results):
            index = self._positions[scene_id]
            for fp, q in outputs.items():
                if fp not in by_fp:
                    raise CacheError(
                        f"a Ray worker built expert fingerprint {fp}, expected one "
                        f"of {sorted(by_fp)}: are the weights the same there?"
                    )
                q = np.asarray(q, dtype=np.float32).reshape(-1)
                if len(q) != len(grasps):
                    raise CacheError(f"{len(q)} outputs for {len(grasps)} grasps in {scene_id}")
                if self._lacks(fp, index):
                    pending.append((fp, index, grasps, q))
                    computed[by_fp[fp]] += 1
            if time.monotonic() - last >= commit_s:
                self._commit(pending)
                pending, last = [], time.monotonic()
        self._commit(pending)
        return computed

    def _lacks(self, fingerprint: str, index: int) -> bool:
        return self.scene_hash(index) not in self._outputs(fingerprint)

    def _commit(self, results: Sequence[tuple[str, int, GraspBatch, np.ndarray]]) -> None:
        """Write one chunk with ``results`` (fingerprint, index, grasps, outputs), then rename
        the manifest that points to it over the old one."""
        if not results:
            return
        name = self._write_chunk(np.concatenate([q for _, _, _, q in results]))
        offset = 0
        for fp, index, grasps, q in results:
            self.manifest["experts"][fp]["outputs"][self.scene_hash(index)] = {
                "scene": self.dataset.ids[index],
                "chunk": name,
                "offset": offset,
                "count": len(q),
                "grasps": grasp_hash(grasps),
                "sha256": output_sha(q),
            }
            offset += len(q)
        write_json(self.root / MANIFEST, self.manifest)

    def _write_chunk(self, outputs: np.ndarray) -> str:
        """Write ``outputs`` as a chunk named by its SHA-256 (unless it is there intact)."""
        data = npy_bytes(outputs)
        name = f"{hashlib.sha256(data).hexdigest()}.npy"
        path = self.root / CHUNKS / name
        if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != name[:-4]:
            write_bytes(path, data)
            self._chunks.pop(name, None)
        return name

    def compact(self) -> None:
        """Rewrite the cache as one chunk in canonical order, dropping entries of scenes no
        longer in the dataset and unreferenced files (what :meth:`build` does at its end)."""
        self.root.mkdir(parents=True, exist_ok=True)
        with FolderLock(self.root):
            self._reload()
            self._compact()

    def _reload(self) -> None:
        """Re-read the manifest (another build may have committed) and drop damaged entries."""
        self.manifest = self._read_manifest()
        self._chunks.clear()
        for fp, key in self.verify():
            del self.manifest["experts"][fp]["outputs"][key]

    def _compact(self) -> None:
        keys = list(dict.fromkeys(self.scene_hash(i) for i in range(len(self.dataset))))
        arrays, layout = [], []
        for fp in sorted(self.manifest["experts"]):
            outputs = self.manifest["experts"][fp]["outputs"]
            for key in (k for k in keys if k in outputs):
                arrays.append(np.asarray(self._read(outputs[key])))
                layout.append((fp, key))
        experts = {
            fp: {"name": x["name"], "outputs": {}} for fp, x in self.manifest["experts"].items()
        }
        if arrays:
            name = self._write_chunk(np.concatenate(arrays))
            offset = 0
            for (fp, key), q in zip(layout, arrays, strict=True):
                old = self.manifest["experts"][fp]["outputs"][key]
                experts[fp]["outputs"][key] = {**old, "chunk": name, "offset": offset}
                offset += len(q)
        manifest = {**self.manifest, "experts": experts}
        if manifest != self.manifest or not (self.root / MANIFEST).exists():
            self.manifest = manifest
            write_json(self.root / MANIFEST, manifest)
        used = chunks_used(experts)
        chunks = self.root / CHUNKS
        for path in [*chunks.glob("*.npy"), *temp_files(chunks), *temp_files(self.root)]:
            if path.name not in used:
                path.unlink(missing_ok=True)
                self._chunks.pop(path.name, None)
