"""Scale-out on Ray: run a function over many items as Ray tasks, results as they finish."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from ecnn.errors import ConfigError

T = TypeVar("T")


def ray_map(
    fn: Callable[[Any, T], Any], shared: Any, items: Sequence[T], address: str, workers: int
) -> Iterator[Any]:
    """Yield ``fn(shared, item)`` for every item, computed as Ray tasks (one CPU each).

    ``address`` is a Ray cluster address (``auto``, ``host:port``) or ``local`` to start a local
    instance with ``workers`` CPUs. ``shared`` is put in the object store once. At most
    ``2 * workers`` tasks are in flight; results come in completion order. Leaving the loop
    early (an error, Ctrl-C) cancels what is still pending.
    """
    try:
        import ray
    except ImportError as e:
        raise ConfigError("--ray needs the 'ray' extra: pip install 'ecnn[ray]'") from e
    started = not ray.is_initialized()
    if started:
        local = address == "local"
        try:
            ray.init(
                address=None if local else address,
                num_cpus=workers if local else None,
                log_to_driver=False,
                include_dashboard=False,
            )
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise ConfigError(f"--ray {address!r}: cannot connect: {e}") from e
    remote = ray.remote(num_cpus=1)(fn)
    shared_ref = ray.put(shared)
    todo = list(items)[::-1]
    pending: list[Any] = []
    try:
        while todo or pending:
            while todo and len(pending) < 2 * workers:
                pending.append(remote.remote(shared_ref, todo.pop()))
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()
