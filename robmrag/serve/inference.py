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
- :class:`RayInferenceService` holds the same parts in one Ray actor that holds a GPU
  (``base.backend: ray``); its :class:`RayServiceClient` has the same ``call`` / ``stats`` /
  ``info``.
- A part is a batch function, or a :class:`Part` that also says what it is and where it computes
  (``info``); :func:`encoder_parts` builds the ``encoders`` section's three encoders as parts
  (``text``, ``image``, ``dense``); :class:`RemoteEncoder` gives a worker the encoder interface
  (``encode`` / ``features``, ``describe``, ``device``) over a client. Which parts a method
  serves is the method layer's business (:mod:`robmrag.serve.method`).

Every client request is answered on its own thread of the service, so concurrent workers'
items meet in the batchers; :meth:`InferenceService.stats` reports the batch sizes reached and
the call times per part. An exception in a part is sent back and raised in the client with the
part's name; a request never hangs on a dead service: its connection breaks, the service is
started again at the same address (up to ``max_restarts`` times) and the request is sent once
more (every part is a pure function of its items); past that the client raises.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import secrets
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Client, Connection, Listener
from pathlib import Path
from typing import Any

import numpy as np

from robmrag.serve.batching import DynamicBatcher

PartsFactory = Callable[..., dict[str, Callable[[list[Any]], Sequence[Any]]]]


class ServiceError(RuntimeError):
    """A part of the service raised; the message names the part and the original error."""


@dataclass
class Part:
    """A served part: its batch function and what reports say about it.

    Attributes:
        fn: ``fn(items) -> results`` (one result per item, in order).
        describe: What it is (an encoder's ``describe()``, a generator's).
        device: Where it computes (``cpu``, ``cuda:0``).
    """

    fn: Callable[[list[Any]], Sequence[Any]]
    describe: str = ""
    device: str = "cpu"

    def __call__(self, items: list[Any]) -> list[Any]:
        return list(self.fn(items))


class ServedParts:
    """The parts behind their batchers: what a service process or a Ray actor holds."""

    def __init__(self, parts: dict[str, Callable[[list[Any]], Sequence[Any]]], max_batch: int,
                 max_wait_s: float) -> None:
        self.batchers = {name: DynamicBatcher(fn, max_batch, max_wait_s, name)
                         for name, fn in parts.items()}
        self.infos = {name: ({"describe": fn.describe, "device": fn.device}
                             if isinstance(fn, Part) else {}) for name, fn in parts.items()}

    def call(self, part: str, items: Sequence[Any]) -> list[Any]:
        """The part's results for ``items`` (each item batched with other callers')."""
        if part not in self.batchers:
            raise KeyError(f"no part {part!r}; the service has {sorted(self.batchers)}")
        futures = [self.batchers[part].submit(x) for x in items]
        return [f.result() for f in futures]

    def stats(self) -> dict[str, Any]:
        return {n: b.stats() for n, b in self.batchers.items()}

    def samples(self) -> dict[str, Any]:
        return {n: b.samples() for n, b in self.batchers.items()}

    def info(self) -> dict[str, dict[str, str]]:
        return dict(self.infos)

    def close(self) -> None:
        for b in self.batchers.values():
            b.close()


def _set_threads(torch_threads: int | None) -> None:
    """The service's threads: torch's and, at the same count, every BLAS / OpenMP pool's
    (:func:`robmrag.parallel.cap_threads`)."""
    if torch_threads is not None:
        from robmrag.parallel import cap_threads

        cap_threads(torch_threads)


def _handle(conn: Connection, served: ServedParts, stop: threading.Event) -> None:
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        op = msg[0]
        try:
            if op == "call":
                conn.send(("ok", served.call(msg[1], msg[2])))
            elif op == "stats":
                conn.send(("ok", served.stats()))
            elif op == "samples":
                conn.send(("ok", served.samples()))
            elif op == "info":
                conn.send(("ok", served.info()))
            elif op == "stop":
                stop.set()
                conn.send(("ok", None))
                return
            else:
                raise ValueError(f"unknown request {op!r}")
        except Exception as e:  # noqa: BLE001 -- the client raises it
            conn.send(("error", f"{type(e).__name__}: {e}"))


def _serve(address: str | tuple, family: str, authkey: bytes, factory: PartsFactory,
           args: tuple, max_batch: int, max_wait_s: float, torch_threads: int | None,
           ready: Connection) -> None:
    """The service process: build the parts, then answer clients until told to stop."""
    try:
        _set_threads(torch_threads)
        served = ServedParts(factory(*args), max_batch, max_wait_s)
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
            threading.Thread(target=_handle, args=(conn, served, stop), daemon=True).start()

    threading.Thread(target=accept, daemon=True).start()
    stop.wait()
    listener.close()
    served.close()


class ServiceClient:
    """A worker's handle on an :class:`InferenceService` (picklable; connects on first use).

    A request whose connection breaks (the service died) is sent once more on a new connection,
    after waiting up to :attr:`RECONNECT_S` for the restarted service to listen.
    """

    #: How long a request waits for a restarted service (building the parts included).
    RECONNECT_S = 300.0

    def __init__(self, address: str | tuple, family: str, authkey: bytes) -> None:
        self.address, self.family, self.authkey = address, family, authkey
        self._conn: Connection | None = None
        self._pid: int | None = None
        self._lock = threading.Lock()

    def __getstate__(self) -> dict[str, Any]:
        return {"address": self.address, "family": self.family, "authkey": self.authkey}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["address"], state["family"], state["authkey"])  # type: ignore[misc]

    def _connect(self, wait_s: float) -> Connection:
        """A new connection, waiting up to ``wait_s`` for a restarting service to listen."""
        deadline = time.monotonic() + wait_s
        while True:
            try:
                return Client(self.address, family=self.family, authkey=self.authkey)
            except OSError:
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.2)

    def _request(self, msg: tuple, retry: bool = True) -> Any:
        """Send ``msg`` and return the answer; on a broken connection, reconnect (waiting for a
        restart) and send it once more, unless ``retry`` is false (a stop request: nothing
        restarts a service that is being closed)."""
        with self._lock:
            for attempt in ((0, 1) if retry else (1,)):
                try:
                    if self._conn is None or self._pid != os.getpid():
                        wait = self.RECONNECT_S if attempt and retry else 0.0
                        self._conn = self._connect(wait)
                        self._pid = os.getpid()
                    self._conn.send(msg)
                    status, value = self._conn.recv()
                    break
                except (EOFError, OSError) as e:
                    # the service died: its supervisor restarts it at the same address, and
                    # every part is a pure function of its items, so the request is sent again
                    self._conn = None
                    if attempt:
                        raise ServiceError(f"inference service at {self.address!r}: "
                                           f"unreachable ({type(e).__name__}: {e})") from e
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

    def samples(self) -> dict[str, Any]:
        """Per part: what :meth:`stats` summarises (:meth:`DynamicBatcher.samples`)."""
        return self._request(("samples",))

    def info(self) -> dict[str, dict[str, str]]:
        """Per part: ``describe`` and ``device`` (empty for a plain function)."""
        return self._request(("info",))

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
        torch_threads: torch's intra-op threads in the service; default this process's
            count. A CPU kernel's reduction order depends on it, so a service on other threads
            than its caller's gives rows that differ in the last bits.
        max_restarts: How often a dead service process is started again, at the same address
            (a supervising thread; :attr:`restarts` counts them).
    """

    def __init__(self, factory: PartsFactory, args: tuple = (), max_batch: int = 16,
                 max_wait_s: float = 0.005, address: str | tuple | None = None,
                 start_timeout_s: float = 300.0, torch_threads: int | None = None,
                 max_restarts: int = 3) -> None:
        if torch_threads is None:
            import torch

            torch_threads = torch.get_num_threads()
        if address is None:
            if hasattr(__import__("socket"), "AF_UNIX"):
                self._tmp = tempfile.mkdtemp(prefix="robmrag-svc-")
                address = str(Path(self._tmp) / "service.sock")
            else:
                address = ("127.0.0.1", 0)
        self.family = "AF_UNIX" if isinstance(address, str) else "AF_INET"
        self.authkey = secrets.token_bytes(32)
        self._spawn_args = (factory, args, max_batch, max_wait_s, torch_threads)
        self.start_timeout_s, self.max_restarts = start_timeout_s, max_restarts
        #: Times the service process died and was started again (:meth:`_watch`).
        self.restarts = 0
        self._closing = threading.Event()
        self.address = self._start(address)
        self._client = ServiceClient(self.address, self.family, self.authkey)
        self._watcher = threading.Thread(target=self._watch, daemon=True,
                                         name="robmrag-inference-watch")
        self._watcher.start()

    def _start(self, address: str | tuple) -> str | tuple:
        """Spawn the service process at ``address`` and wait until it listens; its address."""
        if isinstance(address, str) and os.path.exists(address):
            os.unlink(address)  # a dead service's socket file
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe(duplex=False)
        self.process = ctx.Process(target=_serve, daemon=True, name="robmrag-inference",
                                   args=(address, self.family, self.authkey,
                                         *self._spawn_args, child))
        self.process.start()
        child.close()
        if not parent.poll(self.start_timeout_s):
            self.process.kill()
            raise ServiceError(f"inference service: not ready after {self.start_timeout_s} s")
        try:
            status, value = parent.recv()
        except EOFError:
            self.process.join(5)
            raise ServiceError("inference service: its process exited before it was ready"
                               f" (exit code {self.process.exitcode})") from None
        if status != "ok":
            self.process.join(5)
            raise ServiceError(f"inference service: the parts could not be built: {value}")
        return value

    def _watch(self) -> None:
        """Start the service again, at the same address, whenever its process dies (up to
        ``max_restarts`` times); clients reconnect (:class:`ServiceClient`)."""
        while not self._closing.wait(0.5):
            if self.process.is_alive() or self._closing.is_set():
                continue
            if self.restarts >= self.max_restarts:
                print(f"inference service: died (exit code {self.process.exitcode}) after "
                      f"{self.restarts} restart(s); not restarted again", flush=True)
                return
            self.restarts += 1
            print(f"inference service: died (exit code {self.process.exitcode}); restart "
                  f"{self.restarts} of at most {self.max_restarts}", flush=True)
            try:
                self._start(self.address)
            except ServiceError as e:
                print(f"inference service: the restart failed: {e}", flush=True)
                return

    def client(self) -> ServiceClient:
        """A handle to give workers (picklable)."""
        return ServiceClient(self.address, self.family, self.authkey)

    def stats(self) -> dict[str, Any]:
        """See :meth:`ServiceClient.stats`."""
        return self._client.stats()

    def samples(self) -> dict[str, Any]:
        """See :meth:`ServiceClient.samples`."""
        return self._client.samples()

    def close(self) -> None:
        """Stop the service process (and its supervision)."""
        self._closing.set()
        self._watcher.join(5)
        if self.process.is_alive():
            try:
                self._client._request(("stop",), retry=False)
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


#: The batch method by which each kind of encoder is served (and called through
#: :class:`RemoteEncoder`): one rule for the service and its clients.
ENCODER_BATCH_METHODS: dict[str, str] = {"text": "encode", "image": "encode", "dense": "features"}


def encoder_parts(encoders: dict[str, dict]) -> dict[str, Part]:
    """The ``encoders`` section's encoders as service parts, each by its
    :data:`ENCODER_BATCH_METHODS` method (built here, in the service process)."""
    from robmrag.encoders import build_from_config

    parts: dict[str, Part] = {}
    for kind, cfg in encoders.items():
        enc = build_from_config(kind, cfg)
        parts[kind] = Part(getattr(enc, ENCODER_BATCH_METHODS[kind]), enc.describe(),
                           str(getattr(enc, "device", "cpu")))
    return parts


class RemoteEncoder:
    """An encoder's batch method (``encode`` or ``features``) served by an inference service;
    :meth:`describe` and :attr:`device` are the served encoder's."""

    def __init__(self, client: Any, part: str, method: str = "encode",
                 describe: str | None = None) -> None:
        self.client, self.part, self.method, self._describe = client, part, method, describe

    def _batch(self, inputs: Sequence[Any]) -> np.ndarray:
        return np.stack(self.client.call(self.part, inputs))

    def __getattr__(self, name: str) -> Any:
        if name == self.__dict__.get("method"):
            return self._batch
        raise AttributeError(name)

    def _info(self) -> dict[str, str]:
        if "_served_info" not in self.__dict__:
            self._served_info = self.client.info().get(self.part, {})
        return self._served_info

    @property
    def device(self) -> str:
        """The served encoder's device."""
        return self._info().get("device", "cpu")

    def describe(self) -> str:
        """The served encoder's description, marked as served."""
        what = self._describe if self._describe is not None else self._info().get("describe", "")
        return f"{what} (served by the inference service)"


def remote_encoders(client: Any) -> dict[str, RemoteEncoder]:
    """The service's encoders (:data:`ENCODER_BATCH_METHODS`) as encoders of a client."""
    return {k: RemoteEncoder(client, k, m) for k, m in ENCODER_BATCH_METHODS.items()}


class _ServiceActor:
    """The Ray actor of :class:`RayInferenceService` (built with ``ray.remote`` there)."""

    def __init__(self, factory: PartsFactory, args: tuple, max_batch: int, max_wait_s: float,
                 torch_threads: int | None) -> None:
        _set_threads(torch_threads)
        self.served = ServedParts(factory(*args), max_batch, max_wait_s)

    def call(self, part: str, items: list[Any]) -> list[Any]:
        return self.served.call(part, items)

    def stats(self) -> dict[str, Any]:
        return self.served.stats()

    def samples(self) -> dict[str, Any]:
        return self.served.samples()

    def info(self) -> dict[str, dict[str, str]]:
        return self.served.info()


class RayServiceClient:
    """A worker's handle on a :class:`RayInferenceService` (an actor handle; picklable by Ray)."""

    def __init__(self, actor: Any) -> None:
        self.actor = actor

    def _get(self, ref: Any, what: str) -> Any:
        import ray

        try:
            return ray.get(ref)
        except (ray.exceptions.RayTaskError, ray.exceptions.RayActorError) as e:
            cause = getattr(e, "cause", None) or e
            raise ServiceError(f"inference service, {what}: {type(cause).__name__}: {cause}") \
                from None

    def call(self, part: str, items: Sequence[Any]) -> list[Any]:
        """See :meth:`ServiceClient.call`."""
        return self._get(self.actor.call.remote(part, list(items)), f"call {part}")

    def stats(self) -> dict[str, Any]:
        """See :meth:`ServiceClient.stats`."""
        return self._get(self.actor.stats.remote(), "stats")

    def samples(self) -> dict[str, Any]:
        """See :meth:`ServiceClient.samples`."""
        return self._get(self.actor.samples.remote(), "samples")

    def info(self) -> dict[str, dict[str, str]]:
        """See :meth:`ServiceClient.info`."""
        return self._get(self.actor.info.remote(), "info")

    def close(self) -> None:
        """Nothing to close (Ray holds the connection)."""


class RayInferenceService:
    """The parts of ``factory(*args)`` in one Ray actor holding ``gpus`` GPUs (threaded, so
    that concurrent workers' calls meet in its batchers); the same interface as
    :class:`InferenceService`.

    Args:
        gpus: GPUs the actor holds (``"auto"``: 1 where the cluster has one, else 0).
        ray_address: The cluster to join; ``None`` starts a local Ray instance with
            ``local_cpus`` CPUs for the workers (shut down on :meth:`close`) unless one is
            already running.
        max_concurrency: Calls the actor runs at once (each waits in a batcher).
        max_restarts: How often Ray starts a dead actor again (its calls in flight are retried
            as often).
        gpu_fraction: The share of ``gpus`` this actor asks Ray for (``1 / replicas`` where
            several replicas share the GPUs: :class:`ReplicatedService`).
    """

    def __init__(self, factory: PartsFactory, args: tuple = (), max_batch: int = 16,
                 max_wait_s: float = 0.005, gpus: int | str = "auto",
                 ray_address: str | None = None, local_cpus: int | None = None,
                 torch_threads: int | None = None, max_concurrency: int = 256,
                 max_restarts: int = 3, gpu_fraction: float = 1.0) -> None:
        from robmrag.parallel import import_ray

        ray = import_ray()
        self._started = False
        if not ray.is_initialized():
            if ray_address is None:
                ray.init(num_cpus=local_cpus, include_dashboard=False, log_to_driver=True)
            else:
                ray.init(address=ray_address, log_to_driver=True)
            self._started = True
        if gpus == "auto":
            gpus = 1 if ray.cluster_resources().get("GPU", 0) >= 1 else 0
        self.gpus = int(gpus)
        # a dead actor is started again by Ray, and its calls in flight are sent again (every
        # part is a pure function of its items)
        actor = ray.remote(num_cpus=0, num_gpus=self.gpus * gpu_fraction,
                           max_concurrency=max_concurrency,
                           max_restarts=max_restarts, max_task_retries=max_restarts)(_ServiceActor)
        self.actor = actor.remote(factory, args, max_batch, max_wait_s, torch_threads)
        self._client = RayServiceClient(self.actor)
        self._client.info()  # the parts are built (or their error is raised) here

    def client(self) -> RayServiceClient:
        """A handle to give workers."""
        return RayServiceClient(self.actor)

    def stats(self) -> dict[str, Any]:
        """See :meth:`ServiceClient.stats`."""
        return self._client.stats()

    def samples(self) -> dict[str, Any]:
        """See :meth:`ServiceClient.samples`."""
        return self._client.samples()

    def close(self) -> None:
        """End the actor (and the local Ray instance this service started)."""
        import ray

        if self.actor is not None:
            ray.kill(self.actor)
            self.actor = None
        if self._started:
            ray.shutdown()
            self._started = False

    def __enter__(self) -> RayInferenceService:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def merged_samples(sources: Sequence[Any]) -> dict[str, Any]:
    """Per part, the batches of several services together (each source has ``samples()``:
    a service, or a client of one)."""
    merged: dict[str, Any] = {}
    for src in sources:
        for part, smp in src.samples().items():
            m = merged.setdefault(part, {"sizes": [], "call_s": [], "wait_s": [],
                                         "max_batch": smp["max_batch"],
                                         "max_wait_s": smp["max_wait_s"]})
            for k in ("sizes", "call_s", "wait_s"):
                m[k] += smp[k]
    return merged


def samples_stats(samples: dict[str, Any]) -> dict[str, Any]:
    """Per part, :func:`robmrag.serve.batching.batch_stats` of its samples."""
    from robmrag.serve.batching import batch_stats

    return {part: batch_stats(part, **smp) for part, smp in samples.items()}


class ReplicatedClient:
    """A worker's handle on the replicas of one service (:class:`ReplicatedService`): each
    process sends every request to one replica, ``replicas[pid % n]``. A pool's workers start
    one after another, so their process ids are mostly consecutive and share the replicas out
    evenly; :meth:`replica_stats` shows how they were shared. Picklable (its clients are).
    """

    def __init__(self, clients: Sequence[Any]) -> None:
        if not clients:
            raise ValueError("ReplicatedClient: no replicas")
        self.clients = list(clients)

    @staticmethod
    def _pid() -> int:
        return os.getpid()

    def _mine(self) -> Any:
        return self.clients[self._pid() % len(self.clients)]

    def call(self, part: str, items: Sequence[Any]) -> list[Any]:
        """See :meth:`ServiceClient.call` (this process's replica)."""
        return self._mine().call(part, items)

    def info(self) -> dict[str, dict[str, str]]:
        """See :meth:`ServiceClient.info` (every replica holds the same parts)."""
        return self._mine().info()

    def samples(self) -> dict[str, Any]:
        """Per part, every replica's batches together (:func:`merged_samples`)."""
        return merged_samples(self.clients)

    def stats(self) -> dict[str, Any]:
        """Per part, over every replica: batches, items, batch sizes, median call and queueing
        times (:func:`samples_stats` of :meth:`samples`)."""
        return samples_stats(self.samples())

    def replica_stats(self) -> list[dict[str, Any]]:
        """Each replica's own :meth:`ServiceClient.stats`, in replica order."""
        return [c.stats() for c in self.clients]

    def close(self) -> None:
        """Close this process's connections (the replicas keep running)."""
        for c in self.clients:
            c.close()


class ReplicatedService:
    """``n`` copies of one service on one machine (``serve.replicas``), each holding every part
    and batching the requests of the workers it is given (:class:`ReplicatedClient`).

    One service process serialises its CPU work (decoding, preprocessing, the refinement's
    reconstruction and matching) on a few threads under one interpreter lock; replicas run that
    work side by side, at the price of one copy of the parts (GPU memory, start-up) per replica
    and of smaller batches. ``make(i)`` builds replica ``i`` (an :class:`InferenceService` or a
    :class:`RayInferenceService`); they are closed in reverse order (the first one may own the
    local Ray instance).
    """

    def __init__(self, make: Callable[[int], Any], replicas: int) -> None:
        if replicas < 1:
            raise ValueError(f"ReplicatedService: replicas must be >= 1, got {replicas}")
        from concurrent.futures import ThreadPoolExecutor

        self.services: list[Any] = []
        try:
            # the first alone (it may start Ray for the others), the others side by side
            self.services.append(make(0))
            if replicas > 1:
                with ThreadPoolExecutor(replicas - 1) as pool:
                    futures = [pool.submit(make, i) for i in range(1, replicas)]
                # the pool has waited for every start: keep the started ones to close them
                self.services += [f.result() for f in futures if f.exception() is None]
                failed = [f.exception() for f in futures if f.exception() is not None]
                if failed:
                    raise failed[0]  # type: ignore[misc]
        except BaseException:
            self.close()
            raise

    @property
    def restarts(self) -> int | None:
        """Restarts of every replica's process together (``None`` under Ray)."""
        counts = [getattr(s, "restarts", None) for s in self.services]
        return None if any(c is None for c in counts) else sum(counts)

    def client(self) -> ReplicatedClient:
        """A handle to give workers (picklable)."""
        return ReplicatedClient([s.client() for s in self.services])

    def stats(self) -> dict[str, Any]:
        """Per part, over every replica (:meth:`ReplicatedClient.stats`)."""
        return samples_stats(merged_samples(self.services))

    def replica_stats(self) -> list[dict[str, Any]]:
        """Each replica's own stats, in replica order (how the workers were shared out)."""
        return [s.stats() for s in self.services]

    def close(self) -> None:
        """Stop every replica, the last first."""
        for s in reversed(self.services):
            s.close()
        self.services = []

    def __enter__(self) -> ReplicatedService:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def only_parts(factory: PartsFactory, only: Sequence[str] | None, *args: Any) -> dict[str, Any]:
    """``factory(*args, only=only)``: the parts that ``only`` names (a service factory of its
    own, module level so that it is pickled to the service process)."""
    return factory(*args, only=only)


def part_groups(names: Sequence[str], replicas: int, part_replicas: dict[str, int]
                ) -> list[tuple[tuple[str, ...], int]]:
    """How a method's parts ``names`` are shared out among service processes: the parts that
    ``part_replicas`` names (``serve.part_replicas``), each in its own number of copies, the
    others together in ``replicas`` copies; ``(names, copies)`` per group, the shared group
    first (where it has a part). A name of ``part_replicas`` that is not in ``names`` is
    ignored."""
    apart = [n for n in names if n in part_replicas]
    rest = tuple(n for n in names if n not in part_replicas)
    return ([(rest, replicas)] if rest else []) + [((n,), part_replicas[n]) for n in apart]


class RoutedClient:
    """A worker's handle on a :class:`GroupedService`: each part's requests go to the client of
    the group holding it (a :class:`ReplicatedClient`). ``groups`` pairs each group's part names
    with its client. Picklable (its clients are)."""

    def __init__(self, groups: Sequence[tuple[Sequence[str], Any]]) -> None:
        self.groups = [(tuple(names), c) for names, c in groups]
        self.routes = {n: c for names, c in self.groups for n in names}
        if not self.routes:
            raise ValueError("RoutedClient: no parts")

    def _clients(self) -> list[Any]:
        """Each group's client, in the groups' order."""
        return [c for _, c in self.groups]

    def call(self, part: str, items: Sequence[Any]) -> list[Any]:
        """See :meth:`ServiceClient.call` (the client of the part's group)."""
        if part not in self.routes:
            raise ServiceError(f"inference service: no part {part!r}; the service has "
                               f"{sorted(self.routes)}")
        return self.routes[part].call(part, items)

    def info(self) -> dict[str, dict[str, str]]:
        """See :meth:`ServiceClient.info` (every group's parts)."""
        return {k: v for c in self._clients() for k, v in c.info().items()}

    def samples(self) -> dict[str, Any]:
        """Per part, its group's batches (:meth:`ReplicatedClient.samples`)."""
        return {k: v for c in self._clients() for k, v in c.samples().items()}

    def stats(self) -> dict[str, Any]:
        """Per part, over its group's copies (:func:`samples_stats` of :meth:`samples`)."""
        return samples_stats(self.samples())

    def close(self) -> None:
        """Close this process's connections (the services keep running)."""
        for c in self._clients():
            c.close()


class GroupedService:
    """A method's parts in groups of service processes (``serve.part_replicas``): each group a
    :class:`ReplicatedService` of its own copies, holding only its parts (``make(names, i)``
    builds copy ``i`` of the group of ``names``). With one group this is that group's
    :class:`ReplicatedService`. Groups are started in order and closed in reverse order.
    """

    def __init__(self, make: Callable[[tuple[str, ...], int], Any],
                 groups: Sequence[tuple[tuple[str, ...], int]]) -> None:
        if not groups:
            raise ValueError("GroupedService: no group of parts")
        self.groups: list[tuple[tuple[str, ...], ReplicatedService]] = []
        try:
            for names, copies in groups:
                self.groups.append(
                    (tuple(names), ReplicatedService(lambda i, n=tuple(names): make(n, i),
                                                     copies)))
        except BaseException:
            self.close()
            raise

    @property
    def services(self) -> list[Any]:
        """Every copy of every group, in group order."""
        return [s for _, g in self.groups for s in g.services]

    @property
    def restarts(self) -> int | None:
        """Restarts of every process together (``None`` under Ray)."""
        counts = [g.restarts for _, g in self.groups]
        return None if any(c is None for c in counts) else sum(counts)

    def client(self) -> RoutedClient:
        """A handle to give workers (picklable)."""
        return RoutedClient([(names, g.client()) for names, g in self.groups])

    def stats(self) -> dict[str, Any]:
        """Per part, over its group's copies (:meth:`ReplicatedService.stats`)."""
        return {k: v for _, g in self.groups for k, v in g.stats().items()}

    def items_per_replica(self) -> dict[str, list[int]]:
        """Per part, the items each copy of its group served (how the workers were shared
        out)."""
        out: dict[str, list[int]] = {}
        for _, g in self.groups:
            per = g.replica_stats()
            for part in per[0]:
                out[part] = [r[part]["items"] for r in per]
        return out

    def close(self) -> None:
        """Stop every group, the last first."""
        for _, g in reversed(self.groups):
            g.close()
        self.groups = []

    def __enter__(self) -> GroupedService:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
