"""The best grasps on one RGB-D image: candidates from the antipodal sampler plus generative
proposals, scored by an ensemble or a single expert; image pixels and, given a camera, metres."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ecnn.camera import Camera
from ecnn.data.images import read_depth, read_rgb
from ecnn.data.sample import Sample, check_images
from ecnn.ensemble import Ensemble
from ecnn.errors import ConfigError, ImageError
from ecnn.experts.adapters import fill_invalid_depth
from ecnn.experts.base import Expert, GenerativeExpert
from ecnn.fileio import atomic_path
from ecnn.grasp import GraspBatch
from ecnn.sim.sampler import place_grasps, sample_grasps

PRESET_BY_SIZE = {(300, 300): "sim", (480, 640): "realsense"}


@dataclass
class Prediction:
    """Grasps best first (observation pixels), their world poses when a camera is known."""

    grasps: GraspBatch
    camera: Camera | None
    candidates: int

    def to_dict(self, top: int) -> dict[str, Any]:
        """JSON-friendly description of the ``top`` best grasps."""
        rows = []
        poses = self.camera.to_world(self.grasps[:top]) if self.camera is not None else None
        for k, g in enumerate(self.grasps[:top]):
            row: dict[str, Any] = {
                "u": g.u,
                "v": g.v,
                "depth_m": g.depth,
                "width_px": g.width,
                "angle_rad": g.angle,
                "quality": g.quality,
            }
            if poses is not None:
                row |= {
                    "position_m": poses[k].position.tolist(),
                    "yaw_rad": poses[k].yaw,
                    "opening_m": poses[k].opening,
                }
            rows.append(row)
        return {"candidates": self.candidates, "grasps": rows}


def load_observation(rgb: str | Path, depth: str | Path, camera: Camera | None) -> Sample:
    """An observation from an RGB file and a float depth TIFF (metres); holes are inpainted."""
    image = read_rgb(rgb)
    d = read_depth(depth)
    if d.shape != image.shape[:2]:
        raise ImageError(f"depth is {d.shape} but the RGB image {rgb} is {image.shape[:2]}", depth)
    d = fill_invalid_depth(d, source=str(depth))
    check_images(image, d, source=depth)
    if camera is not None and (camera.height, camera.width) != d.shape:
        raise ConfigError(f"--camera is {camera.height}x{camera.width}, the image {d.shape}")
    return Sample(image, d, Path(rgb).stem, camera=camera)


def default_camera(shape: tuple[int, int]) -> Camera:
    """The preset of that image size (300x300 simulator, 640x480 RealSense-like)."""
    if shape not in PRESET_BY_SIZE:
        raise ConfigError(
            f"no camera preset for a {shape[1]}x{shape[0]} image; pass --camera "
            "FILE (a JSON camera) or a preset name"
        )
    return Camera.preset(PRESET_BY_SIZE[shape])


def predict(
    observation: Sample,
    scorer: Ensemble | Expert,
    candidates: int = 200,
    proposals: int = 5,
    seed: int = 0,
) -> Prediction:
    """Sample candidates, add generative proposals, score them all; best first."""
    camera = observation.camera or default_camera(observation.shape)
    rng = np.random.default_rng(seed)
    cand, _ = sample_grasps(observation.depth, camera, candidates, rng, observation.mask)

    def place(g: GraspBatch) -> GraspBatch:
        return place_grasps(observation.depth, camera, g)

    if isinstance(scorer, Ensemble):
        grasps, _ = scorer.propose(observation, cand, proposals, place)
        return Prediction(grasps, observation.camera, len(grasps))
    if isinstance(scorer, GenerativeExpert):
        maps = scorer.maps(observation)
        cand = GraspBatch.concat([cand, place(scorer.propose(observation, proposals, maps))])
        q = scorer.read_out(maps, cand)
    else:
        q = scorer.score(observation, cand)
    return Prediction(cand.with_quality(q).top(len(cand)), observation.camera, len(cand))


def draw_overlay(observation: Sample, grasps: GraspBatch, path: str | Path, top: int = 5) -> Path:
    """The RGB image with the ``top`` grasps drawn as rectangles (best in green), PNG."""
    image = cv2.cvtColor(observation.rgb, cv2.COLOR_RGB2BGR)
    best = grasps[:top]
    for k, rect in reversed(list(enumerate(best.rectangles()))):
        colour = (0, 200, 0) if k == 0 else (0, 200, 255)
        pts = np.round(rect).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(image, [pts], True, colour, 2 if k == 0 else 1, cv2.LINE_AA)
    out = Path(path)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise ImageError("cannot encode the overlay", out)
    with atomic_path(out) as tmp:
        tmp.write_bytes(encoded.tobytes())
    return out
