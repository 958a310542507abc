"""An inference service: a method's neural parts in one process, batched across its clients.

Issue 16, item 1: simulation workers stay on CPU, and the neural parts (query encoders,
refinement features, the generator) run once per GPU instead of once per worker. This module is
the transport and the batching of that service; which parts a method sends there is the method
layer's business.

- :class:`InferenceService` spawns one process that builds the parts (``factory(*args)`` returns
  ``{name: batch function}``, built *in* that process, so a model is loaded once and where the
  GPU is), puts each behind a :class:`robmrag.serve.batching.DynamicBatcher` and serves them on
  a Unix socket (or a loopback TCP port where a platform has none), with an authentication key.
- :class:`ServiceClient` is what a worker holds: picklable (an address and a key), it connects
  on first use, one connection per process, and calls ``client.call(part, items)``.
- :func:`encoder_parts` builds the ``encoders`` section's three encoders as parts
  (``text``, ``image``, ``dense``); :class:`RemoteEncoder` gives a worker the encoder interface
  (``encode`` / ``features``) over a client.

Every client request is answered on its own thread of the service, so concurrent workers'
items meet in the batchers; :meth:`InferenceService.stats` reports the batch sizes reached and
the call times per part. An exception in a part is sent back and raised in the client with the
part's name; a request never hangs on a dead service (the client's connection breaks).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import secrets
import tempfile
import threading
from collections.abc import Callable, Sequence
from multiprocessing.connection import Client, Connection, Listener
from pathlib import Path
from typing import Any

import numpy as np

from robmrag.serve.batching import DynamicBatcher

PartsFactory = Callable[..., dict[str, Callable[[list[Any]], Sequence[Any]]]]


class ServiceError(RuntimeError):
    """A part of the service raised; the message names the part and the original error."""


def _handle(conn: Connection, batchers: dict[str, DynamicBatcher], stop: threading.Event) -> None:
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        op = msg[0]
        try:
            if op == "call":
                _, part, items = msg
                if part not in batchers:
                    raise KeyError(f"no part {part!r}; the service has {sorted(batchers)}")
                futures = [batchers[part].submit(x) for x in items]
                conn.send(("ok", [f.result() for f in futures]))
            elif op == "stats":
                conn.send(("ok", {n: b.stats() for n, b in batchers.items()}))
            elif op == "stop":
                stop.set()
                conn.send(("ok", None))
                return
            else:
                raise ValueError(f"unknown request {op!r}")
        except Exception as e:  # noqa: BLE001 -- the client raises it
            conn.send(("error", f"{type(e).__name__}: {e}"))


def _serve(address: str | tuple, family: str, authkey: bytes, factory: PartsFactory,
           args: tuple, max_batch: int, max_wait_s: float, ready: Connection) -> None:
    """The service process: build the parts, then answer clients until told to stop."""
    try:
        parts = factory(*args)
        batchers = {name: DynamicBatcher(fn, max_batch, max_wait_s, name)
                    for name, fn in parts.items()}
        listener = Listener(address, family=family, authkey=authkey)
    except Exception as e:  # noqa: BLE001 -- the parent raises it
        ready.send(("error", f"{type(e).__name__}: {e}"))
        return
    ready.send(("ok", listener.address))
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                conn = listener.accept()
            except (OSError, EOFError):
                return
            threading.Thread(target=_handle, args=(conn, batchers, stop), daemon=True).start()

    threading.Thread(target=accept, daemon=True).start()
    stop.wait()
    listener.close()
    for b in batchers.values():
        b.close()


class ServiceClient:
    """A worker's handle on an :class:`InferenceService` (picklable; connects on first use)."""

    def __init__(self, address: str | tuple, family: str, authkey: bytes) -> None:
        self.address, self.family, self.authkey = address, family, authkey
        self._conn: Connection | None = None
        self._pid: int | None = None
        self._lock = threading.Lock()

    def __getstate__(self) -> dict[str, Any]:
        return {"address": self.address, "family": self.family, "authkey": self.authkey}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["address"], state["family"], state["authkey"])  # type: ignore[misc]

    def _request(self, msg: tuple) -> Any:
        with self._lock:
            if self._conn is None or self._pid != os.getpid():
                self._conn = Client(self.address, family=self.family, authkey=self.authkey)
                self._pid = os.getpid()
            self._conn.send(msg)
            status, value = self._conn.recv()
        if status != "ok":
            raise ServiceError(f"inference service, {msg[0]} {msg[1] if len(msg) > 1 else ''}:"
                               f" {value}")
        return value

    def call(self, part: str, items: Sequence[Any]) -> list[Any]:
        """The part's results for ``items``, in order (batched with other clients' items)."""
        return self._request(("call", part, list(items)))

    def stats(self) -> dict[str, Any]:
        """Per part: batches, items, batch-size histogram, median call and queueing times."""
        return self._request(("stats",))

    def close(self) -> None:
        """Close this process's connection (the service keeps running)."""
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None


class InferenceService:
    """One spawned process holding the parts that ``factory(*args)`` builds (module docstring).

    Args:
        factory: A module-level function (it is pickled to the new process) returning
            ``{part name: batch function}``.
        args: Its arguments (picklable).
        max_batch: The most items one call of a part gets.
        max_wait_s: How long a batch waits for more items after its first.
        address: A Unix socket path, or ``(host, port)``; default a fresh socket in a temporary
            folder (loopback ``127.0.0.1`` with a free port where Unix sockets are missing).
        start_timeout_s: How long building the parts may take.
    """

    def __init__(self, factory: PartsFactory, args: tuple = (), max_batch: int = 16,
                 max_wait_s: float = 0.005, address: str | tuple | None = None,
                 start_timeout_s: float = 300.0) -> None:
        if address is None:
            if hasattr(__import__("socket"), "AF_UNIX"):
                self._tmp = tempfile.mkdtemp(prefix="robmrag-svc-")
                address = str(Path(self._tmp) / "service.sock")
            else:
                address = ("127.0.0.1", 0)
        family = "AF_UNIX" if isinstance(address, str) else "AF_INET"
        self.authkey = secrets.token_bytes(32)
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe(duplex=False)
        self.process = ctx.Process(target=_serve, daemon=True, name="robmrag-inference",
                                   args=(address, family, self.authkey, factory, args,
                                         max_batch, max_wait_s, child))
        self.process.start()
        child.close()
        if not parent.poll(start_timeout_s):
            self.process.kill()
            raise ServiceError(f"inference service: not ready after {start_timeout_s} s")
        status, value = parent.recv()
        if status != "ok":
            self.process.join(5)
            raise ServiceError(f"inference service: the parts could not be built: {value}")
        self.address, self.family = value, family
        self._client = ServiceClient(self.address, family, self.authkey)

    def client(self) -> ServiceClient:
        """A handle to give workers (picklable)."""
        return ServiceClient(self.address, self.family, self.authkey)

    def stats(self) -> dict[str, Any]:
        """See :meth:`ServiceClient.stats`."""
        return self._client.stats()

    def close(self) -> None:
        """Stop the service process."""
        if self.process.is_alive():
            try:
                self._client._request(("stop",))
            except (OSError, EOFError, ServiceError):
                pass
            self.process.join(10)
            if self.process.is_alive():
                self.process.kill()
        self._client.close()

    def __enter__(self) -> InferenceService:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def encoder_parts(encoders: dict[str, dict]) -> dict[str, Callable[[list[Any]], Sequence[Any]]]:
    """The ``encoders`` section's encoders as service parts: ``text`` and ``image`` by their
    ``encode``, ``dense`` by its ``features`` (built here, in the service process)."""
    from robmrag.encoders import build_from_config

    parts: dict[str, Callable[[list[Any]], Sequence[Any]]] = {}
    for kind, cfg in encoders.items():
        enc = build_from_config(kind, cfg)
        fn = enc.features if kind == "dense" else enc.encode
        parts[kind] = (lambda f: (lambda items: list(f(items))))(fn)
    return parts


class RemoteEncoder:
    """An encoder's batch method (``encode`` or ``features``) served by an inference service."""

    def __init__(self, client: ServiceClient, part: str, method: str = "encode",
                 describe: str = "") -> None:
        self.client, self.part, self.method, self._describe = client, part, method, describe

    def _batch(self, inputs: Sequence[Any]) -> np.ndarray:
        return np.stack(self.client.call(self.part, inputs))

    def __getattr__(self, name: str) -> Any:
        if name == self.__dict__.get("method"):
            return self._batch
        raise AttributeError(name)

    def describe(self) -> str:
        """The served encoder's description, marked as served."""
        return f"{self._describe} (served by the inference service)"
