"""Where a Dask sweep runs: the address of a scheduler checked and probed, or a TLS cluster of its own.

An address given to ``sweep(executor="dask", address=...)`` is checked in three steps, each
bounded by ``connect_timeout_s``:

1. its form: a string ``SCHEME://HOST:PORT`` with a comm scheme dask.distributed knows
   (``tcp``, ``tls``, ``ws``, ``wss``, ``inproc``, …); ``HOST:PORT`` alone means ``tcp``, as
   in Dask itself;
2. a probe on a thread of its own: Dask's handshake and an ``identity`` request, the whole
   exchange under one :func:`asyncio.wait_for`. dask.distributed bounds only the opening of
   the socket by ``Client(address, timeout=...)``; its handshake read
   (``distributed.comm.core.connect``) waits without a limit, so a port that accepts and
   never answers would hang the client for ever. The probe reads with ``deserialize=False``,
   so nothing the peer sends is unpickled, and it wants the answer of a scheduler (a Dask
   worker or nanny speaks the same protocol but is not one). A peer that is not Dask at all,
   an HTTP server say, sends bytes whose first eight, read as Dask's frame length, ask for
   exabytes: Dask raises ``MemoryError`` there, reported here as "not a Dask scheduler";
3. ``distributed.Client(address, timeout=connect_timeout_s)``, its whole start (socket,
   handshake, registration) cancelled after ``connect_timeout_s`` (:func:`bounded_client`):
   a peer that passes the probe and then goes silent is refused like one that never answers.

Trust: a sweep's results come back from the workers pickled and are unpickled here, so
connecting to a scheduler means running what it (and every client and worker on it) sends.
Connect only to schedulers you run. The cluster a sweep starts itself (``address=None``) is a
``LocalCluster`` on 127.0.0.1 with mutual TLS from :meth:`distributed.security.Security.temporary`:
a key and a self-signed certificate made for this sweep and held in memory only, so no other
process (another user's included) can submit work to its workers or read its results.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import math
import os
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import ConfigError

DEFAULT_CONNECT_TIMEOUT_S = 10.0
"""Default bound [s] on reaching a Dask scheduler (probe, then the client's own connect)."""
MAX_CONNECT_TIMEOUT_S = 3600.0
HOST_PORT_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
"""Comm schemes whose location is HOST:PORT."""


class SchedulerError(ConfigError):
    """A Dask scheduler address that is malformed, does not answer in time or is not a scheduler.

    ``address`` is the address as given.
    """

    def __init__(self, message: str, address: Any) -> None:
        super().__init__(message)
        self.address = address


def check_timeout(value: Any) -> float:
    """``connect_timeout_s`` as a float in (0, 3600] s (NumPy scalars accepted)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigError(f"connect_timeout_s must be a number of seconds, got {value!r} ({type(value).__name__})")
    x = float(value)
    if not (math.isfinite(x) and 0.0 < x <= MAX_CONNECT_TIMEOUT_S):
        raise ConfigError(f"connect_timeout_s must be in (0, {MAX_CONNECT_TIMEOUT_S:g}] s, got {value!r}")
    return x


def _first_line(err: BaseException) -> str:
    """``Type: first line of the message``, and the same of its cause (a refused connection
    behind Dask's "Timed out trying to connect")."""
    text = str(err).strip().splitlines()
    line = f"{type(err).__name__}: {text[0]}" if text else type(err).__name__
    cause = err.__cause__
    if cause is not None and cause is not err and not isinstance(cause, asyncio.TimeoutError | TimeoutError):
        line += f" ({_first_line(cause)})"
    return line


def check_address(address: Any) -> str:
    """The scheduler address ``address`` in the form ``SCHEME://LOCATION``, or a
    :class:`SchedulerError` saying what is wrong with it."""
    form = "a Dask scheduler address is 'tcp://HOST:PORT' (or tls://, ws://, inproc://) or a distributed.Client"
    if not isinstance(address, str):
        raise SchedulerError(f"address {address!r} ({type(address).__name__}) is not valid: {form}", address)
    text = address.strip()
    scheme, sep, location = text.partition("://")
    if not sep:
        scheme, location = "tcp", text
    from distributed.comm import registry
    from distributed.comm.addressing import parse_host_port

    try:
        registry.get_backend(scheme)
    except Exception:
        raise SchedulerError(f"address {address!r} has an unknown scheme {scheme!r}: {form}", address) from None
    if not location:
        raise SchedulerError(f"address {address!r} names no host: {form}", address)
    if scheme in HOST_PORT_SCHEMES:
        try:
            host, port = parse_host_port(location)
            port = int(port)
        except (ValueError, TypeError):
            raise SchedulerError(f"address {address!r} needs HOST:PORT: {form}", address) from None
        if not host or not 0 < port < 65536:
            raise SchedulerError(f"address {address!r}: the port must be in 1 … 65535 and a host given", address)
    return f"{scheme}://{location}"


async def _handshake(address: str, timeout_s: float, connection_args: dict[str, Any]) -> dict[str, Any]:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout_s, deserialize=False, **connection_args)
    try:
        await comm.write({"op": "identity", "reply": True})
        answer = await comm.read()
    finally:
        comm.abort()
    return answer if isinstance(answer, dict) else {"type": repr(answer)[:40]}


def probe(address: str, timeout_s: float, connection_args: dict[str, Any] | None = None) -> dict[str, Any]:
    """Dask's handshake and an ``identity`` request to ``address``, all within ``timeout_s``;
    the scheduler's identity, or a :class:`SchedulerError`. Runs its own event loop on a
    thread of its own (so it works under a running loop, in Jupyter say)."""
    outcome: dict[str, Any] = {}

    def work() -> None:
        try:
            outcome["identity"] = asyncio.run(
                asyncio.wait_for(_handshake(address, timeout_s, connection_args or {}), timeout_s)
            )
        except BaseException as err:  # reported in the caller's thread
            outcome["error"] = err

    thread = threading.Thread(target=work, name="cacc-mpc dask probe", daemon=True)
    thread.start()
    thread.join(timeout_s + 5.0)  # wait_for has cancelled the exchange by then
    err = outcome.get("error")
    if thread.is_alive() or isinstance(err, asyncio.TimeoutError | TimeoutError):
        raise SchedulerError(
            f"the Dask scheduler at {address!r} did not answer within connect_timeout_s={timeout_s:g} s "
            "(nothing listening there that speaks Dask's protocol)",
            address,
        )
    if isinstance(err, MemoryError):
        raise SchedulerError(
            f"{address!r} is not a Dask scheduler: its first bytes are not Dask's protocol (a web server?)", address
        )
    if isinstance(err, OSError):
        raise SchedulerError(f"no Dask scheduler at {address!r}: {_first_line(err)}", address)
    if err is not None:
        raise SchedulerError(f"{address!r} is not a Dask scheduler that can be reached: {_first_line(err)}", address)
    identity = outcome["identity"]
    kind = identity.get("type")
    if not (isinstance(kind, str) and "Scheduler" in kind):
        raise SchedulerError(f"{address!r} answers as {kind!r}, not as a Dask scheduler", address)
    return identity


OWN_CLUSTER_CONFIG: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
}
"""Dask settings of the cluster a sweep starts itself, and why.

- ``worker.profile.enabled``: off. Each worker otherwise samples the stack of its running
  task every 10 ms for the dashboard's profile; this cluster has no dashboard
  (``dashboard_address=None``), so nobody can look at it.
- ``admin.tick.interval`` (20 ms by default), ``admin.system-monitor.interval`` (500 ms) and
  ``worker.memory.monitor-interval`` (100 ms): 1 s. Event-loop health checks and CPU/memory
  polls, on the loop thread of every worker and of the scheduler in the sweep's process; they
  take the GIL from the run that works beside them. A run lasts about a second, so a poll a
  second still sees a worker that outgrows its memory (Dask's limits stay on).

Measured on 16 runs of 200 s (2 workers, 2 cores): these four settings take about 3 s of CPU
off a sweep of about 19 s of simulation (the workers' loop threads 2.2 s, the scheduler 1.1 s).
"""


def worker_start_method() -> str:
    """How Dask's nannies start the worker processes of a sweep's own cluster: as the process
    executor's pool does (:func:`multiprocessing.get_start_method`, ``fork`` on Linux).

    Dask's default is ``spawn``: every worker is a fresh interpreter that imports
    dask.distributed, NumPy and this package again, about 0.7 s of CPU and 1 s of wall time per
    worker before its first run (measured: a 2-worker cluster starts in 2.2 s with ``spawn``,
    1.0 s with ``fork``). A forked worker inherits the imports of the sweep's process. Where
    the interpreter's method is ``spawn`` (macOS, Windows) the workers are spawned there too.
    """
    import multiprocessing

    return multiprocessing.get_start_method(allow_none=True) or multiprocessing.get_context().get_start_method()


def own_cluster(workers: int | None) -> tuple[Any, Any]:
    """A ``LocalCluster`` of ``workers`` single-threaded worker processes on 127.0.0.1 with
    mutual TLS of temporary credentials, and a client of it: (cluster, client). The workers
    start by :func:`worker_start_method` and run under :data:`OWN_CLUSTER_CONFIG`."""
    import dask
    from distributed import Client, LocalCluster
    from distributed.security import Security

    try:
        security = Security.temporary()
    except ImportError:
        raise ConfigError(
            "executor='dask' without an address starts a TLS-secured LocalCluster, which needs the "
            "'cryptography' package: pip install 'cacc-mpc[dask]'"
        ) from None
    settings = {**OWN_CLUSTER_CONFIG, "distributed.worker.multiprocessing-method": worker_start_method()}
    with dask.config.set(settings):  # read by the scheduler, the nannies and the workers as they start
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            protocol="tls://",
            security=security,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        try:
            client = Client(cluster)
        except BaseException:
            cluster.close()
            raise
    return cluster, client


def dask_client(address: Any, workers: int | None, timeout_s: float) -> tuple[Any, Callable[[], None]]:
    """The client a Dask sweep submits to and how to let it go: ``address`` itself when it is a
    ``distributed.Client`` (left open), a cluster of its own when it is None, else a client of
    the scheduler at ``address`` once :func:`probe` has found one there."""
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("executor='dask' needs dask.distributed: pip install 'cacc-mpc[dask]'") from None
    if isinstance(address, Client):
        return address, lambda: None
    if address is None:
        cluster, own = own_cluster(workers)

        def close() -> None:
            own.close()
            cluster.close()

        return own, close
    target = check_address(address)
    from distributed.security import Security

    try:
        connection_args = Security().get_connection_args("client")
    except Exception as err:  # a TLS setting of the Dask config that cannot be loaded
        raise SchedulerError(
            f"Dask's security settings for {address!r} cannot be loaded: {_first_line(err)}", address
        ) from None
    if target.startswith(("tls://", "wss://")) and connection_args.get("ssl_context") is None:
        raise SchedulerError(
            f"{address!r} needs TLS credentials: pass a distributed.Client made with the scheduler's Security "
            "as address, or set them in Dask's config (distributed.comm.tls)",
            address,
        )
    if not target.startswith("inproc://"):  # in-process: nothing on the network to wait for
        probe(target, timeout_s, connection_args)
    try:
        client = bounded_client(Client)(target, timeout=timeout_s)
    except (asyncio.TimeoutError, TimeoutError):
        raise SchedulerError(
            f"the Dask scheduler at {address!r} answered the probe but the client's connection did not complete "
            f"within connect_timeout_s={timeout_s:g} s",
            address,
        ) from None
    except (OSError, ValueError) as err:
        raise SchedulerError(f"no Dask scheduler at {address!r}: {_first_line(err)}", address) from None
    return client, client.close


@functools.cache
def bounded_client(client_class: type) -> type:
    """A subclass of ``distributed.Client`` whose start, handshake and registration included,
    ends within the client's ``timeout``, or raises :class:`TimeoutError` and closes itself.

    ``Client(address, timeout=T)`` bounds only the opening of the socket by ``T``: the
    handshake read that follows (``distributed.comm.core.connect``) waits without a limit, so
    a peer that answers the probe and then accepts the client's connection and says nothing
    used to hang the sweep for ever. The synchronous client starts through
    ``distributed.utils.sync``, whose ``callback_timeout`` cancels the whole start after
    ``T``; this class passes it.
    """

    class BoundedClient(client_class):
        def start(self, **kwargs: Any) -> None:
            if self.asynchronous:  # started on the caller's loop, which bounds it
                return super().start(**kwargs)
            try:
                super().start(callback_timeout=self._timeout, **kwargs)
            except BaseException:
                with contextlib.suppress(Exception):
                    self.close(timeout=self._timeout)
                raise

    return BoundedClient
