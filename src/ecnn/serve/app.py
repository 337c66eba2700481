"""The grasp service as an ASGI app (FastAPI). One scorer is loaded at start and shared.

Requests are served concurrently: uploads are read on the event loop, decoding, undistortion and
the JSON document are built in worker threads. An ensemble's calls share its pool of expert
workers, so frames are pipelined: one request's units (maps, candidate chunks, gate) run while
another's are decoded, sampled or queued. A single expert's scoring takes a lock instead, because
it sets torch's (process-wide) thread count.
Bad input gets a 4xx whose ``error`` is the message ``ecnn predict`` prints for it.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import FastAPI, File, Form, Request, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException

from ecnn.camera_files import read_camera, read_extrinsics
from ecnn.ensemble import Ensemble
from ecnn.errors import EcnnError
from ecnn.experts.base import Expert
from ecnn.predict import load_observation, predict
from ecnn.serve.schemas import Error, Experts, GraspsDocument, Health

DEPTH_HELP = "depth: float32 metres (TIFF, .npy) or 16-bit units (PNG, TIFF, .npy), mm by default"
DRAIN_FACTOR = 4
"""An oversized body is read (and dropped) up to this many times the limit before the 413."""
Upload = tuple[str, bytes]
"""A form file: the name to report in errors and its bytes."""


@dataclass(frozen=True)
class ServeSettings:
    """How ``/grasps`` samples and reports, and the largest request accepted."""

    candidates: int = 200
    proposals: int = 5
    seed: int = 0
    top: int = 5
    max_request_bytes: int = 32 * 2**20


class BodyLimit:
    """ASGI middleware: a request body over ``max_bytes`` is answered 413.

    The rest of the body is read and dropped first (up to :data:`DRAIN_FACTOR` times the limit),
    so that a client still sending gets the answer instead of a broken connection.
    """

    def __init__(self, app: Callable[..., Awaitable[None]], max_bytes: int):
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length", b"0")
        if declared.isdigit() and int(declared) > self.max_bytes:
            await self._drain(receive, 0)
            await JSONResponse({"error": self._message()}, 413)(scope, receive, send)
            return
        seen = 0

        async def limited() -> dict:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > self.max_bytes:
                if message.get("more_body", False):
                    await self._drain(receive, seen)
                raise HTTPException(413, self._message())
            return message

        await self.app(scope, limited, send)

    async def _drain(self, receive: Callable, seen: int) -> None:
        while seen <= DRAIN_FACTOR * self.max_bytes:
            message = await receive()
            seen += len(message.get("body", b""))
            if message["type"] != "http.request" or not message.get("more_body", False):
                return

    def _message(self) -> str:
        return f"request larger than the limit of {self.max_bytes} bytes (--max-request-mb)"


def _experts(scorer: Ensemble | Expert) -> list[Expert]:
    return scorer.experts if isinstance(scorer, Ensemble) else [scorer]


def create_app(scorer: Ensemble | Expert, settings: ServeSettings | None = None) -> FastAPI:
    """The service around an already loaded ensemble or expert."""
    s = settings or ServeSettings()
    combiner = scorer.kind if isinstance(scorer, Ensemble) else f"expert:{scorer.name}"
    scoring = contextlib.nullcontext() if isinstance(scorer, Ensemble) else threading.Lock()
    counts = {"requests": 0, "errors": 0}
    started = time.monotonic()

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        yield
        if isinstance(scorer, Ensemble):
            scorer.close()

    app = FastAPI(
        lifespan=lifespan,
        title="ecnn grasp service",
        description="Grasp poses for an RGB-D image, from an ensemble of grasp networks.",
    )
    app.add_middleware(BodyLimit, max_bytes=s.max_request_bytes)

    def refuse(status: int, message: str) -> JSONResponse:
        counts["errors"] += 1
        return JSONResponse({"error": message}, status)

    @app.exception_handler(EcnnError)
    async def bad_input(_: Request, e: EcnnError) -> JSONResponse:
        return refuse(400, str(e))

    @app.exception_handler(RequestValidationError)
    async def bad_form(_: Request, e: RequestValidationError) -> JSONResponse:
        parts = [f"form field {'.'.join(map(str, x['loc'][1:]))!r}: {x['msg']}" for x in e.errors()]
        return refuse(422, "; ".join(parts))

    @app.exception_handler(HTTPException)
    async def http_error(_: Request, e: HTTPException) -> JSONResponse:
        return refuse(e.status_code, str(e.detail))

    @app.get("/health", response_model=Health)
    def health() -> dict[str, Any]:
        """Liveness and request counts."""
        up = time.monotonic() - started
        return {"status": "ok", "combiner": combiner, **counts, "uptime_s": up}

    @app.get("/experts", response_model=Experts)
    def experts() -> dict[str, Any]:
        """The loaded combiner and its experts."""
        rows = [
            {
                "name": e.name,
                "inputs": e.inputs,
                "weights": None if e.weights is None else e.weights.tag,
                "fingerprint": e.fingerprint,
            }
            for e in _experts(scorer)
        ]
        return {"combiner": combiner, "experts": rows}

    def grasps_document(
        rgb: Upload,
        depth: Upload,
        camera: Upload | None,
        extrinsics: Upload | None,
        depth_scale: float | None,
        top: int,
    ) -> dict[str, Any]:
        cam = None if camera is None else read_camera(camera[1], camera[0])
        ext = None if extrinsics is None else read_extrinsics(extrinsics[1], extrinsics[0])
        obs = load_observation(rgb[1], depth[1], cam, ext, depth_scale, names=(rgb[0], depth[0]))
        with scoring:
            result = predict(obs, scorer, s.candidates, s.proposals, s.seed)
        return {"rgb": rgb[0], "depth": depth[0], **result.to_dict(top)}

    @app.post(
        "/grasps",
        response_model=None,
        responses={
            200: {"model": GraspsDocument},
            400: {"model": Error},
            413: {"model": Error},
            422: {"model": Error},
        },
    )
    async def grasps(
        rgb: Annotated[UploadFile, File(description="RGB image, PNG or JPEG")],
        depth: Annotated[UploadFile, File(description=DEPTH_HELP)],
        camera: Annotated[UploadFile | None, File(description="camera_info YAML/JSON")] = None,
        extrinsics: Annotated[UploadFile | None, File(description="4x4 camera-to-base")] = None,
        depth_scale: Annotated[float | None, Form(description="metres per depth unit")] = None,
        top: Annotated[int | None, Form(description="how many grasps to return")] = None,
    ) -> JSONResponse:
        """The best grasps on one RGB-D image: exactly the ``ecnn predict --json`` document."""
        counts["requests"] += 1

        async def upload(f: UploadFile | None, field: str) -> Upload | None:
            return None if f is None else (f.filename or field, await f.read())

        files = [await upload(f, n) for f, n in ((rgb, "rgb"), (depth, "depth"))]
        extra = [await upload(f, n) for f, n in ((camera, "camera"), (extrinsics, "extrinsics"))]
        doc = await run_in_threadpool(
            grasps_document, *files, *extra, depth_scale, s.top if top is None else top
        )
        return JSONResponse(doc)

    return app
