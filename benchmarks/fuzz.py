"""Byte-level fuzzing of real input files: every mutation must end typed or correct.

Each format is a real file (the shared Cornell and Jacquard samples, the published GR-ConvNet
pickle, a bundled safetensors file and its model card) or one written here in the dataset's own
format (Cornell ``cpos``/``cneg`` rectangles, a Jacquard ``grasps.txt``, an ecnn scene folder
made by ``SceneWriter``). A case takes the file, applies one seeded mutation -- flipped bits,
overwritten bytes, an interesting integer written over a field, a truncation, an insertion, or
a splice from elsewhere in the file or from the other view of the same kind -- and runs the
reader a user would run on it. Outcomes:

- ``ok``: the reader returned a result that passes its checks (a valid Sample, loaded weights);
- ``typed``: an ``ecnn.errors`` error (``typed_unnamed`` counts those whose message does not
  name the mutated file or its folder);
- ``untyped``: any other exception; ``invalid_result``: a result that fails the checks;
- ``hang``: no answer within ``--timeout`` seconds; ``crash``: the worker process died.

Cases run in ``--workers`` worker processes that the driver restarts after a hang or a crash.
Run: ``python benchmarks/fuzz.py --mutations 2000 --seed 0 [--workers 2] [--formats a,b]``;
prints JSON with per-format counts and the first untyped examples.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import select
import selectors
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
JACQUARD_OBJECT = "1a1ec1cfe633adcdebbf11b1629fc16a"
PUBLISHED = "weights/grconvnet3-cornell-rgbd-ch16/epoch_20_iou_0.97"
OPERATIONS = ("flip", "overwrite", "integer", "truncate", "insert", "splice")
INTERESTING = (0, 1, -1, 127, 128, 255, 32767, 65535, 2**31 - 1, -(2**31), 2**32 - 1, 60000)
OUTCOMES = ("ok", "typed", "untyped", "invalid_result", "hang", "crash")

CORNELL_POS = """253.0 319.7
309.0 324.0
307.4 344.6
251.4 340.3
270.1 299.2
305.3 302.2
303.5 343.2
268.3 340.2
NaN NaN
0.0 0.0
0.0 0.0
0.0 0.0
"""
CORNELL_NEG = """239.0 307.0
275.5 307.1
275.5 353.5
239.0 353.4
"""
JACQUARD_GRASPS = """512.4;498.1;-12.5;40.2;20.0
530.0;470.5;77.0;36.8;20.0
488.7;520.3;166.2;52.1;10.0
505.0;505.0;0.0;44.0;15.0
"""


def mutate(data: bytes, donor: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    """One seeded byte-level mutation of ``data`` (``donor``: a file of the same kind)."""
    op = OPERATIONS[int(rng.integers(len(OPERATIONS)))]
    b = bytearray(data)
    at = int(rng.integers(max(len(b), 1)))
    if op == "flip":
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(len(b)))
            b[i] ^= 1 << int(rng.integers(8))
    elif op == "overwrite":
        n = min(int(rng.integers(1, 17)), len(b) - at)
        b[at : at + n] = rng.bytes(n)
    elif op == "integer":
        fmt = ("<b", "<h", ">h", "<i", ">i", "<q")[int(rng.integers(6))]
        bits = 8 * struct.calcsize(fmt)
        value = int(INTERESTING[int(rng.integers(len(INTERESTING)))])
        raw = struct.pack(fmt, (value + 2 ** (bits - 1)) % 2**bits - 2 ** (bits - 1))
        b[at : at + len(raw)] = raw
    elif op == "truncate":
        del b[at:]
    elif op == "insert":
        b[at:at] = rng.bytes(int(rng.integers(1, 65)))
    else:  # splice: a chunk of this file or of the donor, or this file's head on the donor's tail
        source = donor if rng.integers(2) else data
        j, n = int(rng.integers(max(len(source), 1))), int(rng.integers(1, 4097))
        if rng.integers(2):
            b[at : at + n] = source[j : j + n]
        else:
            b = b[:at] + bytearray(source[j:])
    return op, bytes(b)


def check_sample(sample: Any) -> None:
    """Raise AssertionError unless ``sample`` is what a reader may return."""
    from ecnn.data.sample import check_images

    assert sample.rgb.dtype == np.uint8 and sample.rgb.ndim == 3
    assert sample.depth.dtype == np.float32
    check_images(sample.rgb, sample.depth, sample.mask)
    for rect in (sample.positives, sample.negatives):
        assert rect is None or (rect.shape[1:] == (4, 2) and np.isfinite(rect).all())


def make_scene(scene_id: str, seed: int) -> Any:
    """A small seeded scene with every field the store writes."""
    from ecnn.camera import Camera
    from ecnn.data.sample import Sample
    from ecnn.grasp import GraspBatch

    rng = np.random.default_rng(seed)
    depth = np.full((48, 48), 0.6, dtype=np.float32)
    depth[15:30, 18:28] = 0.55
    n = 6
    grasps = GraspBatch.create(
        rng.uniform(8, 40, n), rng.uniform(8, 40, n), 0.57, rng.uniform(5, 15, n), 0.3
    )
    return Sample(
        rgb=rng.integers(0, 255, (48, 48, 3), dtype=np.uint8),
        depth=depth,
        scene_id=scene_id,
        mask=depth < 0.59,
        camera=Camera.overhead(size=48),
        grasps=grasps,
        labels=rng.integers(0, 2, n).astype(np.int8),
        positives=grasps.rectangles()[:2],
        negatives=grasps.rectangles()[2:],
        object_id=f"random:{seed:03d}",
        grasp_info={"analytic": rng.uniform(0, 1, n)},
        meta={"seed": seed},
    )


@dataclass(frozen=True)
class Format:
    """A fuzzed format: its folder, the files mutations hit (in turn), their donors, a reader
    (given the folder and the mutated file) and the other files that reader rewrites."""

    name: str
    folder: str
    targets: tuple[str, ...]
    donors: tuple[str, ...]
    read: Callable[[Path, str], None]
    writes: tuple[str, ...] = ()


def _cornell(folder: Path, target: str) -> None:
    from ecnn.data.cornell import CornellDataset

    check_sample(CornellDataset(folder)[0])


def _jacquard(folder: Path, target: str) -> None:
    from ecnn.data.jacquard import JacquardDataset

    kind = "stereo" if "stereo" in target else "perfect"
    check_sample(JacquardDataset(folder, depth=kind)[0])


def _jacquard_grasps(folder: Path, target: str) -> None:
    from ecnn.data.jacquard import read_grasps

    rect = read_grasps(folder / target).rectangles()
    assert rect.shape[1:] == (4, 2) and np.isfinite(rect).all()


def _grconvnet(folder: Path, target: str) -> None:
    from ecnn.experts.published import load_grconvnet

    net = load_grconvnet(folder / target)
    assert all(bool(t.isfinite().all()) for t in net.state_dict().values())


def _bundled(folder: Path, target: str) -> None:
    from ecnn import experts

    experts.create("ggcnn", weights=folder / "ggcnn-sim-v1.safetensors")


def _safetensors(folder: Path, target: str) -> None:
    # the card records the mutated file's sha256, so the safetensors parser itself is exercised
    from ecnn.fileio import write_json

    card = json.loads((folder / "ggcnn-sim-v1.json").read_text())
    card["sha256"] = hashlib.sha256((folder / target).read_bytes()).hexdigest()
    write_json(folder / "ggcnn-sim-v1.json", card)
    _bundled(folder, target)


def _scenes(folder: Path, target: str) -> None:
    from ecnn.data import dataset_info
    from ecnn.data.store import SceneStore

    store = SceneStore(folder)
    for sample in store:
        check_sample(sample)
    dataset_info(store)  # what ``ecnn dataset info`` adds: completeness and checksums


VIEW = f"0_{JACQUARD_OBJECT}_"
DONOR = f"1_{JACQUARD_OBJECT}_"
JACQUARD_FILES = ("RGB.png", "perfect_depth.tiff", "stereo_depth.tiff", "mask.png")
FORMATS = (
    Format("cornell-png", "cornell", ("pcd0100r.png",), (), _cornell),
    Format("cornell-tiff", "cornell", ("pcd0100d.tiff",), (), _cornell),
    Format("cornell-labels", "cornell", ("pcd0100cpos.txt", "pcd0100cneg.txt"), (), _cornell),
    Format(
        "jacquard-view",
        "jacquard",
        tuple(VIEW + f for f in JACQUARD_FILES),
        tuple(DONOR + f for f in JACQUARD_FILES),
        _jacquard,
    ),
    Format("jacquard-grasps", "jacquard", (VIEW + "grasps.txt",), (), _jacquard_grasps),
    Format("grconvnet-pickle", "grconvnet", ("epoch_20_iou_0.97",), (), _grconvnet),
    Format(
        "safetensors",
        "weights",
        ("ggcnn-sim-v1.safetensors",),
        (),
        _safetensors,
        ("ggcnn-sim-v1.json",),
    ),
    Format("model-card", "weights", ("ggcnn-sim-v1.json",), (), _bundled),
    Format("scene-npz", "scenes", ("scenes/s0.npz",), ("scenes/s1.npz",), _scenes),
    Format("scene-manifest", "scenes", ("manifest.json",), (), _scenes),
)
BY_NAME = {f.name: f for f in FORMATS}


def _segfault(folder: Path, target: str) -> None:
    os.kill(os.getpid(), signal.SIGSEGV)


def _sleep(folder: Path, target: str) -> None:
    time.sleep(3600)


SELF_TEST = {  # readers that crash or hang, to check that the driver counts both and goes on
    "self-test-crash": Format("self-test-crash", "cornell", ("pcd0100cneg.txt",), (), _segfault),
    "self-test-hang": Format("self-test-hang", "cornell", ("pcd0100cneg.txt",), (), _sleep),
}


def build_fixtures(work: Path) -> None:
    """The genuine files of every format under ``work``, and the donors under ``work/donors``."""
    from ecnn.data.store import SceneWriter
    from ecnn.experts.registry import WEIGHTS_DIR

    cornell, jacquard = work / "cornell", work / "jacquard"
    for folder in (cornell, jacquard, work / "grconvnet", work / "weights", work / "donors"):
        folder.mkdir(parents=True, exist_ok=True)
    for name in ("pcd0100r.png", "pcd0100d.tiff"):
        shutil.copy(SHARED / "cornell" / name, cornell / name)
    (cornell / "pcd0100cpos.txt").write_text(CORNELL_POS)
    (cornell / "pcd0100cneg.txt").write_text(CORNELL_NEG)
    for name in JACQUARD_FILES:
        shutil.copy(SHARED / "jacquard" / (VIEW + name), jacquard / (VIEW + name))
        shutil.copy(SHARED / "jacquard" / (DONOR + name), work / "donors" / (DONOR + name))
    (jacquard / (VIEW + "grasps.txt")).write_text(JACQUARD_GRASPS)
    shutil.copy(SHARED / PUBLISHED, work / "grconvnet" / Path(PUBLISHED).name)
    for suffix in (".safetensors", ".json"):
        shutil.copy(WEIGHTS_DIR / f"ggcnn-sim-v1{suffix}", work / "weights")
    with SceneWriter(work / "scenes", meta={"fuzz": True}, expected=["s0", "s1"]) as writer:
        for k in range(2):
            writer.write(make_scene(f"s{k}", k))
    (work / "donors" / "scenes").mkdir()
    shutil.copy(work / "scenes/scenes/s1.npz", work / "donors/scenes/s1.npz")


def run_case(work: Path, fmt: Format, seed: int, case: int) -> dict[str, Any]:
    """Mutate one file of ``fmt`` (restored afterwards), read it; the outcome as a dict."""
    from ecnn.errors import EcnnError

    index = list({**BY_NAME, **SELF_TEST}).index(fmt.name)
    rng = np.random.default_rng([seed, index, case])
    k = case % len(fmt.targets)
    folder, target = work / fmt.folder, fmt.targets[k]
    original = (folder / target).read_bytes()
    donor = (work / "donors" / fmt.donors[k]).read_bytes() if fmt.donors else original
    snapshot = {folder / p: (folder / p).read_bytes() for p in (target, *fmt.writes)}
    op, mutated = mutate(original, donor, rng)
    (folder / target).write_bytes(mutated)
    result: dict[str, Any] = {"format": fmt.name, "case": case, "op": op}
    try:
        fmt.read(folder, target)
        result["outcome"] = "ok"
    except EcnnError as e:
        result["outcome"] = "typed"
        named = Path(target).name in str(e) or str(folder) in str(e)
        result["named"] = named
        if not named:
            result["error"] = f"{type(e).__name__}: {e}"
    except AssertionError as e:
        result.update(outcome="invalid_result", error=f"check failed: {e}")
    except Exception as e:
        frame = traceback.extract_tb(e.__traceback__)[-1]
        result.update(
            outcome="untyped",
            error=f"{type(e).__name__}: {str(e)[:200]}",
            where=f"{Path(frame.filename).name}:{frame.lineno}",
        )
    finally:
        for p, data in snapshot.items():
            p.write_bytes(data)
    return result


def worker(work: Path, seed: int) -> None:
    """Serve cases ``"<format> <case>"`` from stdin, one JSON line each on stdout."""
    import logging
    import warnings

    logging.disable(logging.CRITICAL)
    warnings.simplefilter("ignore")
    out = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # whatever the readers print goes to stderr, not into the protocol
    build_fixtures(work)
    out.write(json.dumps({"ready": True}) + "\n")
    for line in sys.stdin:
        name, case = line.split()
        out.write(
            json.dumps(run_case(work, {**BY_NAME, **SELF_TEST}[name], seed, int(case))) + "\n"
        )


class _Worker:
    """One worker process: ``send`` a case, read its answer line, ``kill`` when it hangs."""

    def __init__(self, scratch: Path, seed: int):
        work = scratch / f"worker-{time.monotonic_ns()}"
        env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT / "src")}
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--worker", str(work), "--seed", str(seed)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
            env=env,
        )
        self.case: tuple[str, int] | None = None
        self.deadline = 0.0
        ready = self.proc.stdout.readline()
        if not ready:
            raise RuntimeError(f"fuzz worker did not start (exit {self.proc.wait()})")

    def send(self, case: tuple[str, int], timeout: float) -> None:
        self.case, self.deadline = case, time.monotonic() + timeout
        self.proc.stdin.write(f"{case[0]} {case[1]}\n")
        self.proc.stdin.flush()

    def kill(self) -> int:
        self.proc.kill()
        return self.proc.wait()


def run(
    mutations: int,
    seed: int,
    workers: int = 2,
    formats: tuple[str, ...] | None = None,
    timeout: float = 30.0,
    scratch: Path | None = None,
) -> dict[str, Any]:
    """Run ``mutations`` cases of each format; per-format outcome counts and examples."""
    names = formats or tuple(BY_NAME)
    cases = [(name, k) for k in range(mutations) for name in names]
    counts = {n: dict.fromkeys((*OUTCOMES, "typed_unnamed"), 0) for n in names}
    examples: dict[str, list[dict]] = {n: [] for n in names}
    start = time.monotonic()
    with contextlib.ExitStack() as stack:
        tmp = Path(scratch or stack.enter_context(tempfile.TemporaryDirectory()))
        pool = [_Worker(tmp, seed) for _ in range(workers)]
        stack.callback(lambda: [w.kill() for w in pool])
        selector = selectors.DefaultSelector()
        todo = list(reversed(cases))
        busy: dict[int, _Worker] = {}

        def record(res: dict[str, Any]) -> None:
            c = counts[res["format"]]
            c[res["outcome"]] += 1
            c["typed_unnamed"] += res.get("named") is False
            bad = res["outcome"] != "ok" and (res["outcome"] != "typed" or not res["named"])
            if bad and len(examples[res["format"]]) < 5:
                examples[res["format"]].append(res)

        def replace(w: _Worker, outcome: str, code: int) -> None:
            name, case = w.case
            record({"format": name, "case": case, "outcome": outcome, "exit": code})
            selector.unregister(w.proc.stdout)
            busy.pop(id(w))
            pool[pool.index(w)] = _Worker(tmp, seed)

        while todo or busy:
            for w in pool:
                if id(w) not in busy and todo:
                    w.send(todo.pop(), timeout)
                    busy[id(w)] = w
                    selector.register(w.proc.stdout, selectors.EVENT_READ, w)
            wait = max(0.0, min(w.deadline for w in busy.values()) - time.monotonic())
            for key, _ in selector.select(wait):
                w = key.data
                line = w.proc.stdout.readline()
                if not line:
                    replace(w, "crash", w.kill())
                    continue
                record(json.loads(line))
                selector.unregister(w.proc.stdout)
                busy.pop(id(w))
            for w in [w for w in busy.values() if time.monotonic() > w.deadline]:
                if not select.select([w.proc.stdout], [], [], 0)[0]:  # answered: read it next
                    replace(w, "hang", w.kill())
    return {
        "mutations_per_format": mutations,
        "seed": seed,
        "workers": workers,
        "seconds": round(time.monotonic() - start, 1),
        "formats": {n: {"tried": mutations, **counts[n]} for n in names},
        "totals": {o: sum(c[o] for c in counts.values()) for o in (*OUTCOMES, "typed_unnamed")},
        "examples": {n: e for n, e in examples.items() if e},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mutations", type=int, default=2000, help="cases per format")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds per case")
    parser.add_argument("--formats", help=f"comma-separated subset of {','.join(BY_NAME)}")
    parser.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.worker, args.seed)
        return
    formats = tuple(args.formats.split(",")) if args.formats else None
    unknown = set(formats or ()) - set(BY_NAME)
    if unknown:
        parser.error(f"unknown formats {sorted(unknown)}; known: {', '.join(BY_NAME)}")
    doc = run(args.mutations, args.seed, args.workers, formats, args.timeout)
    print(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
