"""camera_info files, undistortion and hand-eye transforms."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from ecnn.camera import Camera
from ecnn.camera_files import CameraInfo, camera_info_dict, read_camera, read_extrinsics, write_yaml
from ecnn.errors import DataError, ImageError

K = [615.0, 0.0, 320.5, 0.0, 614.0, 240.25, 0.0, 0.0, 1.0]
D = [-0.12, 0.03, 0.001, -0.0005, 0.0]
P = [600.0, 0.0, 318.0, 0.0, 0.0, 601.0, 238.0, 0.0, 0.0, 0.0, 1.0, 0.0]

CALIBRATION = f"""image_width: 640
image_height: 480
camera_name: d435_color
camera_matrix:
  rows: 3
  cols: 3
  data: {K}
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: {D}
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: {P}
"""
MESSAGE = f"""header:
  frame_id: camera_color_optical_frame
height: 480
width: 640
distortion_model: plumb_bob
{{d}}: {D}
{{k}}: {K}
{{r}}: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
{{p}}: {P}
binning_x: 0
binning_y: 0
"""


def test_every_camera_info_spelling_gives_the_same_camera(tmp_path):
    files = {"calib.yaml": CALIBRATION}
    files["ros1.yaml"] = MESSAGE.replace("{d}", "D").replace("{k}", "K")
    files["ros1.yaml"] = files["ros1.yaml"].replace("{r}", "R").replace("{p}", "P")
    files["ros2.yaml"] = MESSAGE.format(d="d", k="k", r="r", p="p")
    files["calib.json"] = json.dumps(yaml.safe_load(CALIBRATION))
    for name, text in files.items():
        (tmp_path / name).write_text(text)
        info = read_camera(tmp_path / name)
        i = info.intrinsics
        assert (i.fx, i.fy, i.cx, i.cy, i.width, i.height) == (615, 614, 320.5, 240.25, 640, 480)
        assert info.distortion == tuple(D) and info.distorted, name
        assert info.camera.intrinsics.fx == 600 and info.camera.intrinsics.cy == 238  # P
        np.testing.assert_array_equal(info.camera.extrinsics, np.eye(4))


def test_presets_and_the_ecnn_json_still_work(tmp_path):
    preset = read_camera("realsense").camera
    assert preset.intrinsics == Camera.realsense().intrinsics
    np.testing.assert_array_equal(preset.extrinsics, Camera.realsense().extrinsics)
    cam = Camera.overhead(size=120)
    (tmp_path / "cam.json").write_text(json.dumps(cam.to_dict()))
    got = read_camera(tmp_path / "cam.json")
    assert got.camera.intrinsics == cam.intrinsics and not got.distorted
    np.testing.assert_array_equal(got.camera.extrinsics, cam.extrinsics)
    write_yaml(tmp_path / "info.yaml", camera_info_dict(cam))
    assert read_camera(tmp_path / "info.yaml").camera.intrinsics == cam.intrinsics


def test_a_resized_image_scales_the_intrinsics_and_another_aspect_is_refused(tmp_path):
    (tmp_path / "c.yaml").write_text(CALIBRATION)
    info = read_camera(tmp_path / "c.yaml")
    half = info.fit(240, 320)
    assert half.intrinsics == info.intrinsics.scaled(320, 240)
    assert half.camera.intrinsics.fx == 300 and half.camera.intrinsics.cx == pytest.approx(158.75)
    with pytest.raises(ImageError, match=r"c\.yaml.*640x480.*300x300"):
        info.fit(300, 300)


def test_undistortion_undoes_the_lens(tmp_path):
    (tmp_path / "c.yaml").write_text(
        CALIBRATION.replace(str(P), str(K[:3] + [0] + K[3:6] + [0] + K[6:] + [0]))
    )
    info = read_camera(tmp_path / "c.yaml")
    yy, xx = np.mgrid[:480, :640]
    clean = np.stack([(xx // 16 % 2) * 200, (yy // 16 % 2) * 200, 80 + 0 * xx], -1).astype(np.uint8)
    depth = (0.5 + 0.001 * (xx // 32) + 0.01 * (yy // 48)).astype(np.float32)
    # distort: each raw pixel shows the clean pixel its ray lands on after undistortion
    k = np.array(K).reshape(3, 3)
    pts = np.stack([xx, yy], -1).reshape(-1, 1, 2).astype(np.float64)
    ideal = cv2.undistortPoints(pts, k, np.array(D), P=k).reshape(480, 640, 2).astype(np.float32)
    raw_rgb = cv2.remap(clean, ideal[..., 0], ideal[..., 1], cv2.INTER_LINEAR)
    raw_depth = cv2.remap(depth, ideal[..., 0], ideal[..., 1], cv2.INTER_NEAREST)
    rgb, d = info.undistort(raw_rgb, raw_depth)
    inner = (slice(40, -40), slice(40, -40))
    before = np.abs(raw_rgb[inner].astype(int) - clean[inner]).mean()
    after = np.abs(rgb[inner].astype(int) - clean[inner]).mean()
    assert before > 10 and after < before / 4
    assert np.mean(d[inner] == depth[inner]) > 0.95  # nearest: stored values, not blends
    assert set(np.unique(d)) <= set(np.unique(raw_depth)) | {0.0}
    assert CameraInfo(info.intrinsics).undistort(raw_rgb, raw_depth)[0] is raw_rgb


def test_bad_camera_files_name_the_file(tmp_path):
    cases = {
        "tabs.yaml": ("image_width: [1\n  bad", "invalid YAML"),
        "list.yaml": ("- 1\n- 2\n", "not a camera file"),
        "nok.yaml": ("image_width: 640\nimage_height: 480\n", "camera_matrix"),
        "short.yaml": (CALIBRATION.replace(str(K), "[1, 2, 3]"), "3x3"),
        "model.yaml": (CALIBRATION.replace("plumb_bob", "kannala"), "not supported"),
        "focal.yaml": (CALIBRATION.replace("615.0", "-615.0"), "positive"),
        "code.yaml": ("!!python/object/apply:os.getcwd []\n", "invalid YAML"),  # never run
    }
    for name, (text, reason) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(DataError, match=reason) as e:
            read_camera(tmp_path / name)
        assert e.value.path == tmp_path / name
    with pytest.raises(DataError, match="cannot read"):
        read_camera(tmp_path / "nope.yaml")


def _pose() -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("xyz", [178, 3, 40], degrees=True).as_matrix()
    t[:3, 3] = [0.45, -0.1, 0.62]
    return t


def test_extrinsics_from_yaml_json_npy_and_translation_quaternion(tmp_path):
    t = _pose()
    write_yaml(tmp_path / "m.yaml", {"matrix": t.tolist()})
    (tmp_path / "m.json").write_text(json.dumps(t.tolist()))
    np.save(tmp_path / "m.npy", t)
    write_yaml(tmp_path / "rc.yaml", {"rows": 4, "cols": 4, "data": t.ravel().tolist()})
    q = Rotation.from_matrix(t[:3, :3]).as_quat()
    pose = dict(zip(("x", "y", "z", "qx", "qy", "qz", "qw"), [*t[:3, 3], *q], strict=True))
    write_yaml(tmp_path / "eh.yaml", {"transformation": {k: float(v) for k, v in pose.items()}})
    for name in ("m.yaml", "m.json", "m.npy", "rc.yaml", "eh.yaml"):
        np.testing.assert_allclose(read_extrinsics(tmp_path / name), t, atol=1e-12, err_msg=name)


def test_bad_extrinsics_are_refused(tmp_path):
    t = _pose()
    scaled, row, nan, mirror = t.copy(), t.copy(), t.copy(), t.copy()
    scaled[:3, :3] *= 1.01
    row[3, 0] = 0.1
    nan[0, 3] = np.nan
    mirror[:3, 0] *= -1
    cases = {
        "scaled": (scaled, "not a rotation"),
        "row": (row, "last row"),
        "nan": (nan, "non-finite"),
        "mirror": (mirror, "not a rotation"),
        "small": (np.eye(3), "4x4"),
    }
    for name, (m, reason) in cases.items():
        np.save(tmp_path / f"{name}.npy", m)
        with pytest.raises(DataError, match=reason) as e:
            read_extrinsics(tmp_path / f"{name}.npy")
        assert e.value.path == tmp_path / f"{name}.npy"
    write_yaml(tmp_path / "k.yaml", {"pose": [1, 2]})
    with pytest.raises(DataError, match="4x4 matrix"):
        read_extrinsics(tmp_path / "k.yaml")
    with pytest.raises(DataError, match="extrinsics.upload"):
        read_extrinsics(b"[[1, 0], [0, 1]]", name="extrinsics.upload")
