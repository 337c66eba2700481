"""``ecnn serve``: the grasp service over HTTP (FastAPI + uvicorn)."""

from __future__ import annotations

import argparse
import logging
from typing import Any

from ecnn.cli.common import add_command

log = logging.getLogger(__name__)


def _serve(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    from ecnn.errors import ConfigError

    try:
        import uvicorn

        from ecnn.serve import ServeSettings, create_app
    except ImportError as e:
        raise ConfigError(
            f"ecnn serve needs the 'serve' extra (pip install 'ecnn[serve]'): {e}"
        ) from e
    from ecnn.predict import load_scorer

    if args.max_request_mb <= 0 or args.top < 1 or args.candidates < 1:
        raise ConfigError("--max-request-mb, --top and --candidates must be positive")
    scorer = load_scorer(args.ensemble, args.expert, args.weights)
    settings = ServeSettings(
        args.candidates, args.proposals, args.seed, args.top, int(args.max_request_mb * 2**20)
    )
    app = create_app(scorer, settings)
    log.info("serving on http://%s:%d (OpenAPI page: /docs)", args.host, args.port)
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return {"host": args.host, "port": args.port, "stopped": True}, "stopped"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``serve`` command."""
    p = add_command(sub, "serve", _serve, "serve grasps over HTTP (POST /grasps, GET /health)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (8000)")
    p.add_argument("--ensemble", help="ensemble file (default: the bundled grasp-image one)")
    p.add_argument("--expert", help="a single expert by name instead of an ensemble")
    p.add_argument("--weights", help="weights tag or file for --expert")
    p.add_argument("--top", type=int, default=5, help="grasps per answer unless asked (5)")
    p.add_argument("--candidates", type=int, default=200, help="sampled candidates (200)")
    p.add_argument("--proposals", type=int, default=5, help="proposals per generative expert")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    p.add_argument(
        "--max-request-mb", type=float, default=32.0, help="largest request body, MiB (32)"
    )
