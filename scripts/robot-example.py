"""Write the ``examples/robot`` set from the simulator: what a RealSense-style camera over a
robot's table records. A test object (random_urdfs 750-899, never the 900-999 hold-out) is
dropped on the table and seen from 0.6 m by a 640x480 camera (D435 colour intrinsics) whose
image top points away from the robot. Files: ``rgb.png``, ``depth.png`` (16-bit millimetres,
0 = no reading: a RealSense-like invalid band on the left and scattered dropouts),
``camera_info.yaml`` (camera_calibration format), ``handeye.yaml`` (4x4 camera-to-base, the base
0.45 m behind the table centre) and ``scene.json`` (the object and its base-frame position).

Run: ``.venv/bin/python scripts/robot-example.py [--out examples/robot] [--seed 0]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ecnn.camera import Camera, Intrinsics, look_at
from ecnn.camera_files import camera_info_dict, write_yaml
from ecnn.data.images import write_depth_png, write_png
from ecnn.fileio import write_json
from ecnn.sim.objects import parse_objects
from ecnn.sim.scene import SceneConfig, SensorModel, SimScene

BASE_IN_WORLD = np.array([-0.45, 0.0, 0.0])
"""Where the robot base stands in the simulator's (table) frame."""
INVALID_BAND_PX = 12
DROPOUT = 0.005


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="examples/robot")
    parser.add_argument("--object", default="random:780")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    (spec,) = parse_objects(args.object)
    if spec.object_id not in {o.object_id for o in parse_objects("test")}:
        raise SystemExit(f"{args.object} is not a test object (random:750-899)")
    rng = np.random.default_rng(args.seed)
    pose = look_at(np.array([0.0, 0.0, 0.6]), np.zeros(3), np.array([1.0, 0.0, 0.0]))
    camera = Camera(Intrinsics(615.0, 615.0, 320.0, 240.0, 640, 480), pose)
    config = SceneConfig(size=480, randomize=False, sensor=SensorModel(holes=0, rgb_noise=0.0))
    with SimScene(config, camera) as sim:
        obj = sim.drop(spec, rng)
        obs = sim.observe(obj, rng)
    depth = obs.depth.copy()
    depth[:, :INVALID_BAND_PX] = 0.0
    depth[rng.random(depth.shape) < DROPOUT] = 0.0
    out = Path(args.out)
    write_png(out / "rgb.png", obs.rgb)
    write_depth_png(out / "depth.png", depth)
    write_yaml(out / "camera_info.yaml", camera_info_dict(camera, "sim_d435_color"))
    camera_to_base = np.eye(4)
    camera_to_base[:3, 3] = -BASE_IN_WORLD
    camera_to_base = camera_to_base @ camera.extrinsics
    write_yaml(out / "handeye.yaml", {"matrix": np.round(camera_to_base, 12).tolist()})
    write_json(
        out / "scene.json",
        {
            "object": spec.object_id,
            "seed": args.seed,
            "object_position_base_m": (np.asarray(obj.position) - BASE_IN_WORLD).tolist(),
        },
    )


if __name__ == "__main__":
    main()
