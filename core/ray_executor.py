"""Per-object work on a Ray cluster, with :func:`core.workers.run_in_workers`'s contract.

:func:`run_on_ray` starts ``workers`` Ray actors (one CPU each); each makes its state once with
``init`` (a renderer: scene reuse, bounded memory) and then ``work``\\ s the items it is handed,
one at a time, so the driver always knows which item an actor holds. Only the items (mesh
paths, tasks with their configs) travel to the actors and only the small outcomes come back:
the actors write their objects straight into the output root, which must be on a filesystem
every node sees, with the same atomic per-object rename as local workers, so a rerun resumes.

An actor that dies (its process killed, out of memory) is restarted by Ray and its item retried
up to ``max_retries`` times; an item that still fails gets ``on_death(index, None)``. Work
functions skip objects that are already complete, so a retry after a finished write does not
produce an object twice. ``address``: None starts a local Ray instance with ``workers`` CPUs
(shut down at the end); ``auto`` or ``ray://HOST:PORT`` / ``HOST:PORT`` joins a running cluster.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Callable, Sequence

from core.errors import InputError


class _Actor:
    """A Ray actor holding one ``init()`` state for many items."""

    def __init__(self, init: Callable[[], Any], work: Callable[..., Any]):
        self.state = init()
        self.work = work

    def run(self, item: Any) -> tuple[Any, int, str]:
        import ray

        done = [0]

        def progress(n: int) -> None:
            done[0] += n

        return self.work(self.state, item, progress), done[0], ray.get_runtime_context().get_node_id()



def parse_address(address: str) -> tuple[str, int]:
    """(host, port) of a Ray cluster address ``HOST:PORT`` or ``ray://HOST:PORT`` (no host: this
    machine); InputError for anything else (``auto`` is not parsed: Ray finds that cluster)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536 or any(c.isspace() or c == "/" for c in host):
        raise InputError(f"--ray-address must be auto or HOST:PORT (a port in 1..65535), got {address!r}")
    return host.strip("[]") or "127.0.0.1", int(port)


def probe_address(address: str, timeout_s: float = 5.0) -> None:
    """InputError unless something answers on the host:port of ``address`` (Ray itself would wait
    minutes for an address where nothing listens)."""
    import socket

    host, port = parse_address(address)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise InputError(f"cannot reach the Ray cluster at {address}: nothing answers there ({exc.strerror or exc})") from None


def start_ray(address: str | None, workers: int) -> bool:
    """Connect to (``address``) or start a local Ray instance; True when this call started one."""
    import ray

    if ray.is_initialized():
        return False
    if address and address != "auto":
        probe_address(address)
    try:
        if address:
            ray.init(address=address, log_to_driver=False, include_dashboard=False)
        else:
            ray.init(num_cpus=workers, log_to_driver=False, include_dashboard=False)
    except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        raise InputError(f"cannot reach {where}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    return not address


def run_on_ray(
    init: Callable[[], Any], work: Callable[..., Any], items: Sequence[Any], workers: int,
    on_result: Callable[[int, Any], None], on_death: Callable[[int, int | None], Any],
    on_progress: Callable[[int], None] | None = None, address: str | None = None, max_retries: int = 2,
) -> dict[str, int]:
    """Run ``work(state, item, progress)`` for every item on ``workers`` Ray actors; ``on_result``
    (or ``on_death`` with the outcome it returns, for an item whose actor kept dying) in the driver.
    Returns the number of items done on each Ray node (by node id)."""
    try:
        import ray
        from ray.exceptions import RayActorError, WorkerCrashedError
    except ImportError:
        raise InputError("--executor ray needs Ray: pip install 'ray>=2.60'") from None
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    started = start_ray(address, workers)
    try:
        remote = ray.remote(num_cpus=1, max_restarts=max_retries, max_task_retries=max_retries)(_Actor)
        actors = [remote.remote(init, work) for _ in range(min(workers, len(items)))]
        queue = deque(range(len(items)))
        idle = list(actors)
        pending: dict[Any, tuple[int, Any]] = {}
        per_node: dict[str, int] = {}
        while queue or pending:
            while queue and idle:
                actor, index = idle.pop(), queue.popleft()
                pending[actor.run.remote(items[index])] = (index, actor)
            ready, _ = ray.wait(list(pending), num_returns=1)
            index, actor = pending.pop(ready[0])
            try:
                result, units, node = ray.get(ready[0])
            except (RayActorError, WorkerCrashedError) as exc:
                if "creation task" in str(exc):  # init itself fails: every actor would, stop here
                    cause = str(exc).strip().splitlines()[-1]
                    raise RuntimeError(f"Ray actors cannot start their state: {cause}") from None
                on_result(index, on_death(index, None))
                actor = remote.remote(init, work)  # the old one is gone for good: a fresh actor
            else:
                if on_progress is not None and units:
                    on_progress(units)
                per_node[node] = per_node.get(node, 0) + 1
                on_result(index, result)
            idle.append(actor)
        return per_node
    finally:
        if started:
            ray.shutdown()
