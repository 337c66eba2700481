"""``ecnn predict``: the best grasps on one RGB-D image."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ecnn.cli.common import add_command


def _camera(value: str | None) -> Any:
    from ecnn.camera import Camera

    if value is None:
        return None
    return Camera.load(value) if Path(value).suffix == ".json" else Camera.preset(value)


def _predict(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    from ecnn.ensemble import Ensemble, bundled
    from ecnn.errors import ConfigError
    from ecnn.experts import create
    from ecnn.predict import draw_overlay, load_observation, predict

    if args.ensemble is not None and args.expert is not None:
        raise ConfigError("give one of --ensemble FILE and --expert NAME, not both")
    if args.expert is not None:
        scorer = create(args.expert, weights=args.weights)
    else:
        scorer = Ensemble.load(args.ensemble or bundled("grasp-image"))
    obs = load_observation(args.rgb, args.depth, _camera(args.camera))
    result = predict(obs, scorer, args.candidates, args.proposals, args.seed)
    doc = {"rgb": args.rgb, "depth": args.depth, **result.to_dict(args.top)}
    if args.overlay:
        doc["overlay"] = str(draw_overlay(obs, result.grasps, args.overlay, args.top))
    lines = []
    for g in doc["grasps"]:
        where = (
            f" -> ({', '.join(f'{x:.3f}' for x in g['position_m'])}) m, yaw "
            f"{g['yaw_rad']:.2f} rad, opening {1000 * g['opening_m']:.1f} mm"
            if "position_m" in g
            else ""
        )
        lines.append(
            f"q {g['quality']:.3f} at ({g['u']:.1f}, {g['v']:.1f}) px, angle "
            f"{g['angle_rad']:.2f} rad, width {g['width_px']:.1f} px{where}"
        )
    return doc, "\n".join(lines)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``predict`` command."""
    p = add_command(sub, "predict", _predict, "the best grasps on one RGB-D image")
    p.add_argument("--rgb", required=True, help="RGB image (PNG)")
    p.add_argument("--depth", required=True, help="float32 depth TIFF in metres")
    p.add_argument(
        "--camera",
        help="preset (sim, realsense) or a camera JSON file; with it the "
        "grasps are also given in metres",
    )
    p.add_argument(
        "--ensemble",
        help="ensemble file (.safetensors with its .json; default: the "
        "bundled grasp-image ensemble)",
    )
    p.add_argument("--expert", help="a single expert by name instead of an ensemble")
    p.add_argument("--weights", help="weights tag or file for --expert")
    p.add_argument("--overlay", help="write the image with the grasps drawn (PNG)")
    p.add_argument("--top", type=int, default=5, help="how many grasps to report (default 5)")
    p.add_argument("--candidates", type=int, default=200, help="sampled candidates (200)")
    p.add_argument("--proposals", type=int, default=5, help="proposals per generative expert")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
