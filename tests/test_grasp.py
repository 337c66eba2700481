"""Grasp batches, rectangles, IoU and the detection metric."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from ecnn.grasp import (
    Grasp,
    GraspBatch,
    angle_difference,
    detection_accuracy,
    iou,
    matches,
    normalize_angle,
)

coord = st.floats(-500, 500, allow_nan=False)
size = st.floats(1.0, 200.0, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)


def test_normalize_angle_range_and_period():
    a = np.linspace(-20, 20, 1001)
    n = normalize_angle(a)
    assert np.all(n >= -np.pi / 2) and np.all(n < np.pi / 2)
    assert np.allclose(np.sin(2 * n), np.sin(2 * a))
    assert normalize_angle(np.pi / 2) == pytest.approx(-np.pi / 2)
    assert isinstance(normalize_angle(0.3), float)


def test_angle_difference_is_mod_pi():
    assert angle_difference(0.1, 0.1 + np.pi) == pytest.approx(0.0, abs=1e-12)
    assert angle_difference(-np.pi / 2 + 0.05, np.pi / 2 - 0.05) == pytest.approx(0.1)


def test_rectangle_corner_order_is_cornell():
    """Corners 0->1 run along the closing axis; 1->2 along the jaw."""
    g = GraspBatch.create([100.0], [50.0], 0.5, [40.0], [0.0], jaw=[10.0])
    r = g.rectangles()[0]
    assert np.allclose(r[1] - r[0], [40.0, 0.0])
    assert np.allclose(np.abs(r[2] - r[1]), [0.0, 10.0])
    assert np.allclose(r.mean(axis=0), [100.0, 50.0])
    # Counter-clockwise on screen: a positive angle points the axis up the image (-v).
    up = GraspBatch.create([0.0], [0.0], 0, [10.0], [np.pi / 4]).rectangles()[0]
    d = up[1] - up[0]
    assert d[0] > 0 and d[1] < 0


@settings(max_examples=200, deadline=None)
@given(coord, coord, size, size, angle)
def test_rectangle_round_trip(u, v, w, jaw, a):
    g = GraspBatch.create([u], [v], 0.4, [w], [a], jaw=[jaw])
    back = GraspBatch.from_rectangles(g.rectangles(), depth=0.4)
    assert np.allclose(back.data, g.data, atol=1e-6 * max(1.0, abs(u), abs(v)))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coord, coord, size, size, angle), min_size=2, max_size=6))
def test_iou_matches_independent_polygon_computation(rows):
    arr = np.array(rows)
    g = GraspBatch.create(arr[:, 0] / 10, arr[:, 1] / 10, 0, arr[:, 2], arr[:, 4], jaw=arr[:, 3])
    rects = g.rectangles()
    got = iou(rects[0], rects)
    a = Polygon(rects[0])
    for k, r in enumerate(rects):
        b = Polygon(r)
        expected = a.intersection(b).area / a.union(b).area
        assert got[k] == pytest.approx(expected, abs=1e-6)
    assert got[0] == pytest.approx(1.0)
    assert np.all((got >= 0) & (got <= 1 + 1e-9))


def test_iou_of_shifted_rectangle():
    g = GraspBatch.create([0.0, 5.0, 100.0], [0.0] * 3, 0, [10.0] * 3, [0.0] * 3, jaw=[10.0] * 3)
    got = iou(g.rectangles()[0], g.rectangles())
    assert got == pytest.approx([1.0, 50 / 150, 0.0])
    assert iou(g.rectangles()[0], np.zeros((0, 4, 2))).shape == (0,)


def test_matches_needs_angle_and_iou():
    truth = GraspBatch.create([50.0], [50.0], 0, [40.0], [0.0])
    assert matches(Grasp(52, 50, 0, 40, np.deg2rad(20)), truth)
    assert not matches(Grasp(52, 50, 0, 40, np.deg2rad(40)), truth)  # angle off by 40°
    assert not matches(Grasp(90, 50, 0, 40, 0.0), truth)  # no overlap
    assert matches(Grasp(50, 50, 0, 40, np.pi - 0.1), truth)  # mod pi
    assert not matches(Grasp(50, 50, 0, 40, 0.0), GraspBatch.empty())


def test_detection_accuracy_top_k():
    truth = [GraspBatch.create([50.0], [50.0], 0, [40.0], [0.0])] * 2
    good = GraspBatch.create([50.0], [50.0], 0, [40.0], [0.0], quality=0.5)
    bad = GraspBatch.create([200.0], [200.0], 0, [40.0], [0.0], quality=0.9)
    both = GraspBatch.concat([bad, good])
    assert detection_accuracy([both, bad], truth, k=1) == 0.0
    assert detection_accuracy([both, bad], truth, k=2) == 0.5
    with pytest.raises(ValueError):
        detection_accuracy([both], truth)


def test_batch_indexing_and_helpers():
    g = GraspBatch.create(
        np.arange(5.0), np.arange(5.0), 0.5, 10.0, 0.0, quality=[0.1, 0.9, 0.5, 0.9, 0.2]
    )
    assert len(g) == 5 and isinstance(g[0], Grasp) and g[0].jaw == 5.0
    assert len(g[g.quality > 0.4]) == 3
    assert list(g.top(3).u) == [1.0, 3.0, 2.0]
    assert np.all(g.with_quality(0.0).quality == 0) and g.quality[1] == 0.9
    assert GraspBatch.from_grasps(list(g)) == g
    assert len(GraspBatch.concat([])) == 0
    assert len(GraspBatch.create([], [])) == 0
    one = GraspBatch.create([1], [2], 0.3, [8], [0.2]).rectangles()[0]
    assert np.allclose(Grasp(1, 2, 0.3, 8, 0.2).rectangle(), one)
    with pytest.raises(ValueError):
        GraspBatch(np.zeros((3, 4)))


def test_iou_is_fast_for_thousands():
    rng = np.random.default_rng(0)
    g = GraspBatch.create(
        rng.uniform(0, 300, 5000),
        rng.uniform(0, 300, 5000),
        0,
        rng.uniform(10, 60, 5000),
        rng.uniform(-2, 2, 5000),
    )
    t = time.perf_counter()
    out = iou(g.rectangles()[0], g.rectangles())
    assert time.perf_counter() - t < 1.0
    assert out.shape == (5000,)
