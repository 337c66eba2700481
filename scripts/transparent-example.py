"""Write the ``examples/transparent`` set from the simulator: a transparent object as an
active-stereo (RealSense-like) camera records it. A test object (random_urdfs 750-899, never the
900-999 hold-out) under the ``transparent`` condition (:mod:`ecnn.sim.conditions`) is seen from
0.6 m by a 640x480 camera (D435 colour intrinsics, the ``realsense`` preset) with the
``realsense`` sensor model: the depth reads the table through most of the object, with holes on it
and flying pixels on its rim; the colour image shows a faint, tinted object with highlights over
the refracted table. Files: ``rgb.png``, ``depth.png`` (16-bit millimetres, 0 = no reading),
``camera_info.yaml`` (camera_calibration format) and ``scene.json`` (the object, its pixel
position and how much of it the depth misses).

Run: ``.venv/bin/python scripts/transparent-example.py [--out examples/transparent] [--seed 0]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ecnn.camera import Camera
from ecnn.camera_files import camera_info_dict, write_yaml
from ecnn.data.images import write_depth_png, write_png
from ecnn.fileio import write_json
from ecnn.sim.objects import parse_objects
from ecnn.sim.scene import SceneConfig, SimScene
from ecnn.sim.sensors import StereoSensor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="examples/transparent")
    parser.add_argument("--object", default="random:780")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    (spec,) = parse_objects(args.object)
    if spec.object_id not in {o.object_id for o in parse_objects("test")}:
        raise SystemExit(f"{args.object} is not a test object (random:750-899)")
    rng = np.random.default_rng(args.seed)
    camera = Camera.realsense()
    config = SceneConfig(
        randomize=False, sensor=StereoSensor(rgb_noise=0.0), conditions="transparent"
    )
    with SimScene(config, camera) as sim:
        obj = sim.drop(spec, rng)
        obs, clean = sim.observe_with_truth(obj, rng)
    out = Path(args.out)
    write_png(out / "rgb.png", obs.rgb)
    write_depth_png(out / "depth.png", obs.depth)
    write_yaml(out / "camera_info.yaml", camera_info_dict(camera, "sim_d435_color"))
    rows, cols = np.nonzero(obs.mask)
    seen = obs.depth[obs.mask]
    write_json(
        out / "scene.json",
        {
            "object": spec.object_id,
            "seed": args.seed,
            "condition": obs.condition,
            "sensor": "realsense",
            "object_box_px": [int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max())],
            "object_pixels": int(obs.mask.sum()),
            "object_pixels_without_depth": round(float(np.mean(seen == 0)), 4),
            "object_pixels_true_depth": round(
                float(np.mean(np.abs(seen - clean[obs.mask]) < 0.005)), 4
            ),
            "render": obs.meta["render"],
        },
    )


if __name__ == "__main__":
    main()
