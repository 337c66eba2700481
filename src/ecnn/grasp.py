"""Planar antipodal grasps on an image, grasp rectangles, IoU and the detection metric.

Conventions (the GG-CNN / GR-ConvNet ones, so Cornell files and published weights agree):

- ``u`` is the pixel column, ``v`` the pixel row of the grasp centre; ``depth`` is the depth of
  the gripper tip in metres along the camera axis.
- ``angle`` is the angle of the closing axis, counter-clockwise as seen on the screen
  (``atan2(-dv, du)``), normalised to ``[-pi/2, pi/2)`` because a grasp is symmetric under pi.
- ``width`` is the opening in pixels, along the closing axis; ``jaw`` is the size of the jaws
  across it (the rectangle's other side). Without a jaw size, ``width / 2`` is used, as GG-CNN does.
- A rectangle is 4 corners ``(x, y)`` in Cornell's order: corners 0 -> 1 run along the closing
  axis, corners 1 -> 2 along the jaw.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import shapely

ANGLE_TOLERANCE = np.deg2rad(30.0)
IOU_THRESHOLD = 0.25
FIELDS = ("u", "v", "depth", "width", "angle", "quality", "jaw")


def normalize_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Map angles to ``[-pi/2, pi/2)`` (a grasp is the same under a turn of pi)."""
    wrapped = (np.asarray(angle, dtype=np.float64) + np.pi / 2) % np.pi - np.pi / 2
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def angle_difference(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Absolute angle difference mod pi, in ``[0, pi/2]``."""
    return np.abs(normalize_angle(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)))


@dataclass(frozen=True)
class Grasp:
    """One planar grasp on an image (see the module docstring for the conventions)."""

    u: float
    v: float
    depth: float
    width: float
    angle: float
    quality: float = 1.0
    jaw: float | None = None

    def rectangle(self) -> np.ndarray:
        """The grasp as 4 corners ``(x, y)`` in Cornell's order, shape (4, 2)."""
        return GraspBatch.from_grasps([self]).rectangles()[0]


class GraspBatch:
    """N grasps backed by one ``(N, 7)`` float64 array with columns :data:`FIELDS`.

    Columns are exposed as attributes (``batch.u``, ``batch.angle``...); indexing with an int
    gives a :class:`Grasp`, with a slice, mask or index array a new batch.
    """

    __slots__ = ("data",)

    def __init__(self, data: np.ndarray):
        data = np.asarray(data, dtype=np.float64)
        if data.ndim != 2 or data.shape[1] != len(FIELDS):
            raise ValueError(f"GraspBatch needs an (N, {len(FIELDS)}) array, got {data.shape}")
        self.data = data

    @classmethod
    def create(
        cls,
        u: Sequence[float] | np.ndarray,
        v: Sequence[float] | np.ndarray,
        depth: Sequence[float] | np.ndarray | float = 0.0,
        width: Sequence[float] | np.ndarray | float = 0.0,
        angle: Sequence[float] | np.ndarray | float = 0.0,
        quality: Sequence[float] | np.ndarray | float = 1.0,
        jaw: Sequence[float] | np.ndarray | float | None = None,
    ) -> GraspBatch:
        """Build a batch from columns; scalars broadcast, angles are normalised."""
        u = np.asarray(u, dtype=np.float64).reshape(-1)
        n = len(u)
        cols = [
            np.broadcast_to(np.asarray(c, dtype=np.float64), (n,))
            for c in (u, v, depth, width, angle, quality)
        ]
        cols[4] = normalize_angle(cols[4])
        jaw_col = cols[3] / 2 if jaw is None else np.broadcast_to(np.asarray(jaw, float), (n,))
        return cls(np.stack([*cols, jaw_col], axis=1) if n else np.zeros((0, len(FIELDS))))

    @classmethod
    def empty(cls) -> GraspBatch:
        """A batch of no grasps."""
        return cls(np.zeros((0, len(FIELDS))))

    @classmethod
    def from_grasps(cls, grasps: Iterable[Grasp]) -> GraspBatch:
        """Stack single grasps into a batch."""
        rows = [
            (
                g.u,
                g.v,
                g.depth,
                g.width,
                normalize_angle(g.angle),
                g.quality,
                g.width / 2 if g.jaw is None else g.jaw,
            )
            for g in grasps
        ]
        return cls(np.array(rows, dtype=np.float64).reshape(-1, len(FIELDS)))

    @classmethod
    def concat(cls, batches: Iterable[GraspBatch]) -> GraspBatch:
        """Join batches end to end."""
        arrays = [b.data for b in batches]
        return cls(np.concatenate(arrays, axis=0)) if arrays else cls.empty()

    @classmethod
    def from_rectangles(
        cls,
        rectangles: np.ndarray,
        depth: float | np.ndarray = 0.0,
        quality: float | np.ndarray = 1.0,
    ) -> GraspBatch:
        """Grasps from ``(N, 4, 2)`` corner arrays in Cornell's order."""
        r = np.asarray(rectangles, dtype=np.float64).reshape(-1, 4, 2)
        centre = r.mean(axis=1)
        axis = r[:, 1] - r[:, 0]
        jaw = np.linalg.norm(r[:, 2] - r[:, 1], axis=1)
        return cls.create(
            centre[:, 0],
            centre[:, 1],
            depth,
            np.linalg.norm(axis, axis=1),
            np.arctan2(-axis[:, 1], axis[:, 0]),
            quality,
            jaw,
        )

    def rectangles(self) -> np.ndarray:
        """Corners ``(N, 4, 2)`` as ``(x, y)`` in Cornell's order."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        along = np.stack([c, -s], axis=1) * (self.width / 2)[:, None]
        across = np.stack([s, c], axis=1) * (self.jaw / 2)[:, None]
        centre = np.stack([self.u, self.v], axis=1)
        return np.stack(
            [
                centre - along - across,
                centre + along - across,
                centre + along + across,
                centre - along + across,
            ],
            axis=1,
        )

    def with_quality(self, quality: np.ndarray | float) -> GraspBatch:
        """A copy with the quality column replaced."""
        data = self.data.copy()
        data[:, 5] = quality
        return GraspBatch(data)

    def top(self, k: int) -> GraspBatch:
        """The ``k`` grasps of highest quality, best first (stable for ties)."""
        order = np.argsort(-self.quality, kind="stable")[:k]
        return self[order]

    def __len__(self) -> int:
        return self.data.shape[0]

    def __iter__(self) -> Iterator[Grasp]:
        return (self[i] for i in range(len(self)))

    def __getitem__(self, index: int | slice | np.ndarray) -> Grasp | GraspBatch:
        if isinstance(index, int | np.integer):
            return Grasp(*(float(x) for x in self.data[index]))
        return GraspBatch(self.data[index])

    def __eq__(self, other: object) -> bool:
        return isinstance(other, GraspBatch) and np.array_equal(self.data, other.data)

    def __repr__(self) -> str:
        return f"GraspBatch(n={len(self)})"

    u = property(lambda self: self.data[:, 0], doc="pixel column of the centre")
    v = property(lambda self: self.data[:, 1], doc="pixel row of the centre")
    depth = property(lambda self: self.data[:, 2], doc="gripper-tip depth, metres")
    width = property(lambda self: self.data[:, 3], doc="opening, pixels")
    angle = property(lambda self: self.data[:, 4], doc="closing-axis angle, radians")
    quality = property(lambda self: self.data[:, 5], doc="quality in [0, 1]")
    jaw = property(lambda self: self.data[:, 6], doc="jaw size across the axis, pixels")


def iou(rectangle: np.ndarray, rectangles: np.ndarray) -> np.ndarray:
    """IoU of one ``(4, 2)`` rectangle against ``(M, 4, 2)`` rectangles, shape (M,)."""
    others = np.asarray(rectangles, dtype=np.float64).reshape(-1, 4, 2)
    if len(others) == 0:
        return np.zeros(0)
    one = shapely.polygons(np.asarray(rectangle, dtype=np.float64))
    polys = shapely.polygons(others)
    inter = shapely.area(shapely.intersection(one, polys))
    union = shapely.area(one) + shapely.area(polys) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def matches(
    grasp: Grasp | GraspBatch,
    truth: GraspBatch,
    angle_tolerance: float = ANGLE_TOLERANCE,
    iou_threshold: float = IOU_THRESHOLD,
) -> bool:
    """The detection match: some true rectangle within the angle tolerance with IoU above it."""
    one = GraspBatch.from_grasps([grasp]) if isinstance(grasp, Grasp) else grasp
    if len(truth) == 0:
        return False
    close = angle_difference(one.angle[0], truth.angle) < angle_tolerance
    if not close.any():
        return False
    return bool((iou(one.rectangles()[0], truth.rectangles()[close]) > iou_threshold).any())


def detection_accuracy(
    predictions: Sequence[GraspBatch], truths: Sequence[GraspBatch], k: int = 1
) -> float:
    """Share of images where one of the top-``k`` predicted grasps matches a true rectangle."""
    if len(predictions) != len(truths):
        raise ValueError(f"{len(predictions)} predictions for {len(truths)} images")
    if not predictions:
        return float("nan")
    hits = [any(matches(g, t) for g in p.top(k)) for p, t in zip(predictions, truths, strict=True)]
    return float(np.mean(hits))
