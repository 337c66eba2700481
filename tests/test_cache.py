"""The expert-output cache: keyed by fingerprint, atomic, resumable after SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from ecnn.cache import ExpertCache
from ecnn.data.store import SceneStore, SceneWriter
from ecnn.errors import CacheError
from ecnn.grasp import GraspBatch

from conftest import ROOT, make_scene


class ToyExpert:
    """Quality = a fixed function of the grasp, scaled by ``k`` (its 'weights')."""

    def __init__(self, name: str = "toy", k: float = 0.5):
        self.name, self.k, self.calls = name, k, 0

    @property
    def fingerprint(self) -> str:
        return f"{self.name}-{self.k}"

    def score(self, observation, grasps: GraspBatch) -> np.ndarray:
        self.calls += 1
        return (np.sin(grasps.u + grasps.v) * 0.5 + 0.5) * self.k


def _store(root, n=4):
    with SceneWriter(root) as w:
        for i in range(n):
            w.write(make_scene(f"s{i:03d}", seed=i))
    return SceneStore(root)


def test_build_then_read_without_recomputing(tmp_path):
    ds = _store(tmp_path / "ds")
    a, b = ToyExpert("a", 0.5), ToyExpert("b", 0.9)
    cache = ExpertCache(tmp_path / "cache", ds)
    assert cache.build([a, b]) == {"a": 4, "b": 4}
    again = ExpertCache(tmp_path / "cache", ds)
    assert again.build([a, b]) == {"a": 0, "b": 0}
    s = ds[2]
    grasps, _ = s.labelled_grasps()
    out = again.outputs([a.fingerprint, b.fingerprint], s.scene_id, grasps)
    assert out.shape == (len(grasps), 2)
    assert np.allclose(out[:, 0], a.score(s, grasps)) and np.allclose(out[:, 1], b.score(s, grasps))
    assert isinstance(again.get(a.fingerprint, s.scene_id), np.memmap)  # memory-mapped read
    info = again.info()
    assert info["experts"]["a"]["complete"] and info["experts"]["b"]["scenes"] == 4


def test_new_weights_mean_recomputation_not_stale_reads(tmp_path):
    ds = _store(tmp_path / "ds", 2)
    cache = ExpertCache(tmp_path / "cache", ds)
    cache.build([ToyExpert("a", 0.5)])
    new = ToyExpert("a", 0.7)
    with pytest.raises(CacheError, match="no outputs of expert"):
        cache.get(new.fingerprint, "s000")
    assert cache.build([new]) == {"a": 2}
    s = ds[0]
    g, _ = s.labelled_grasps()
    assert np.allclose(cache.get(new.fingerprint, "s000"), new.score(s, g))


def test_cache_for_another_dataset_or_other_grasps_is_refused(tmp_path):
    ds = _store(tmp_path / "ds", 2)
    ExpertCache(tmp_path / "cache", ds).build([ToyExpert()])
    other = _store(tmp_path / "other", 3)
    with pytest.raises(CacheError, match="is a cache for dataset"):
        ExpertCache(tmp_path / "cache", other)
    cache = ExpertCache(tmp_path / "cache", ds)
    moved = GraspBatch(ds[0].labelled_grasps()[0].data + 1.0)
    with pytest.raises(CacheError, match="other grasps"):
        cache.get(ToyExpert().fingerprint, "s000", moved)


BUILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from ecnn.cache import ExpertCache
    from ecnn.data.store import SceneStore

    class Slow:
        name = "slow"
        fingerprint = "slow-1"
        def score(self, observation, grasps):
            time.sleep(0.3)
            return np.full(len(grasps), 0.25)

    ExpertCache(sys.argv[2], SceneStore(sys.argv[1])).build([Slow()])
""")


def test_sigkill_mid_build_leaves_a_cache_that_loads_and_resumes(tmp_path):
    ds = _store(tmp_path / "ds", 12)
    script = tmp_path / "build.py"
    script.write_text(BUILD)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path / "ds"), str(tmp_path / "cache")], env=env
    )
    chunks = tmp_path / "cache" / "slow-1" / "chunks"
    deadline = time.time() + 60
    while time.time() < deadline and len(list(chunks.glob("*.npy"))) < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    cache = ExpertCache(tmp_path / "cache", ds)
    done = len(ds) - len(cache.missing("slow-1"))
    assert 3 <= done < len(ds)
    for sid in list(cache.index("slow-1")):
        assert np.allclose(cache.get("slow-1", sid), 0.25)

    class Fast:
        name, fingerprint = "slow", "slow-1"

        def score(self, observation, grasps):
            return np.full(len(grasps), 0.25)

    assert cache.build([Fast()]) == {"slow": len(ds) - done}
    assert not cache.missing("slow-1")
    assert (tmp_path / "cache" / "slow-1" / "outputs.npy").exists()
