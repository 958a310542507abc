"""The inference service (robmrag.serve.inference) on CPU: the params' real encoders in one
spawned process, served to clients, batched across concurrent callers."""

from __future__ import annotations

import os
import pickle
import threading
from pathlib import Path

import numpy as np
import pytest

from robmrag.serve.inference import (
    InferenceService,
    RemoteEncoder,
    ServiceError,
    encoder_parts,
)

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def encoders_cfg() -> dict:
    from robmrag.config import load_params

    _, P = load_params(ROOT / "profiles" / "tiny.yaml")
    return P.encoders.as_dict()


@pytest.fixture(scope="module")
def one_thread():
    """This process on one torch thread, as a simulation worker is: the service must follow
    its caller's thread count (a spawned process would take every core, and a CPU kernel's
    reduction order changes with the thread count)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def local(encoders_cfg: dict, one_thread) -> dict:
    """The same parts in this process (the in-worker path)."""
    return encoder_parts(encoders_cfg)


@pytest.fixture(scope="module")
def service(encoders_cfg: dict, one_thread):
    with InferenceService(encoder_parts, (encoders_cfg,), max_batch=8, max_wait_s=0.02) as svc:
        yield svc


def _images(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (96, 128, 3), dtype=np.uint8) for _ in range(n)]


def test_served_rows_equal_the_in_process_encoders(service, local: dict) -> None:
    """One client, one request at a time: each request is its own batch, so the rows are the
    in-process encoders' for the same inputs, bit for bit."""
    client = service.client()
    images = _images(3)
    texts = ["open the drawer", "pull the left door of the cabinet"]
    for part, items in (("image", images), ("dense", images), ("text", texts)):
        served = np.stack(client.call(part, items))
        assert np.array_equal(served, np.stack(local[part](items))), part
    dense = RemoteEncoder(client, "dense", "features", "EfficientNet-Lite0")
    assert np.array_equal(dense.features(images[:2]), np.stack(local["dense"](images[:2])))
    assert "served by the inference service" in dense.describe()


def test_concurrent_clients_are_batched_and_get_their_own_rows(service, local: dict) -> None:
    images = _images(16, seed=1)
    alone = [local["image"]([im])[0] for im in images]
    client = service.client()
    before = service.stats()["image"]["items"]
    out: dict[int, np.ndarray] = {}
    barrier = threading.Barrier(8)

    def worker(k: int) -> None:
        c = pickle.loads(pickle.dumps(client))  # what a worker process receives
        barrier.wait()
        for i in range(k, 16, 8):
            out[i] = c.call("image", [images[i]])[0]

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(16):  # batching may round differently; the rows stay the same features
        np.testing.assert_allclose(out[i], alone[i], rtol=1e-4, atol=1e-5)
    st = service.stats()["image"]
    assert st["items"] - before == 16 and st["batch_size_max"] > 1, st


def test_errors_name_the_part(service) -> None:
    with pytest.raises(ServiceError, match="no part 'generator'"):
        service.client().call("generator", [1])
    with pytest.raises(ServiceError, match="image"):
        service.client().call("image", ["not an image"])
    assert service.client().call("text", ["still serving"])  # the service survived both
    with pytest.raises(ServiceError, match="could not be built"):
        InferenceService(encoder_parts, ({"text": {"name": "no-such-encoder"}},))


def test_a_method_without_parts_refuses_a_service() -> None:
    from robmrag.config import load_params
    from robmrag.evaluate.method import MethodSpec
    from robmrag.methods import build_method, get_method

    _, P = load_params(ROOT / "profiles" / "tiny.yaml")
    assert get_method("robmrag").parts is not None and get_method("random_pixel").parts is None
    with pytest.raises(ValueError, match="no served parts"):
        build_method(P, MethodSpec("r", method="random_pixel"), service=object())


def test_info_names_each_part_and_its_device(service, local: dict) -> None:
    info = service.client().info()
    assert set(info) == {"text", "image", "dense"}
    assert all(v["device"] == "cpu" and v["describe"] for v in info.values()), info
    enc = RemoteEncoder(service.client(), "image")
    assert enc.device == "cpu" and info["image"]["describe"] in enc.describe()


def test_the_ray_actor_serves_the_same_rows(encoders_cfg: dict, local: dict, one_thread) -> None:
    """base.backend ray: the same parts in one Ray actor (no GPU here: gpus auto gives 0)."""
    pytest.importorskip("ray")
    from robmrag.serve.inference import RayInferenceService

    images = _images(2, seed=3)
    with RayInferenceService(encoder_parts, (encoders_cfg,), max_batch=4, local_cpus=1) as svc:
        assert svc.gpus == 0
        client = pickle.loads(pickle.dumps(svc.client()))
        assert np.array_equal(np.stack(client.call("dense", images)),
                              np.stack(local["dense"](images)))
        assert svc.stats()["dense"]["items"] == 2
        with pytest.raises(ServiceError, match="no part 'generate'"):
            client.call("generate", [None])


@pytest.mark.parametrize("key,value,expected", [("mode", "gpu", "one of in_worker, service"),
                                                ("max_batch", 0, "an integer >= 1"),
                                                ("gpus", -1, "'auto' or an integer >= 0"),
                                                ("threads", 0, "null or an integer >= 1"),
                                                ("replicas", 0, "an integer >= 1"),
                                                ("part_replicas", {"generate": 0},
                                                 "a part name mapped to an integer >= 1")])
def test_a_bad_serve_value_names_its_key(key: str, value: object, expected: str) -> None:
    from robmrag.config import load_params, params_from_dict
    from robmrag.errors import ConfigError

    raw, _ = load_params(ROOT / "profiles" / "tiny.yaml")
    raw["serve"][key] = value
    with pytest.raises(ConfigError, match=f"serve.{key}") as e:
        params_from_dict(raw, "tiny.yaml")
    assert expected in str(e.value)


def _pid_parts() -> dict:
    """A part answering with its service process's id (module level: pickled to the service)."""
    return {"pid": lambda items: [os.getpid() for _ in items]}


def _blas_parts() -> dict:
    from threadpoolctl import threadpool_info

    def pools(items: list) -> list:
        return [[p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
                for _ in items]

    return {"blas": pools}


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: every pool has one thread")
def test_the_service_caps_its_loaded_blas_pool_to_its_torch_threads() -> None:
    # numpy (and its BLAS pool, one thread per core) is loaded before the service sets threads
    with InferenceService(_blas_parts, torch_threads=1) as svc:
        (pools,) = svc.client().call("blas", [0])
    assert pools and set(pools) == {1}


def _wait_for(cond, timeout: float = 60.0) -> None:
    import time

    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.1)


def test_a_dead_service_is_started_again_and_the_request_sent_once_more(monkeypatch) -> None:
    with InferenceService(_pid_parts, max_restarts=1) as svc:
        client = pickle.loads(pickle.dumps(svc.client()))
        (first,) = client.call("pid", [0])
        assert first == svc.process.pid
        svc.process.kill()
        (second,) = client.call("pid", [0])  # the broken connection, then the new process
        assert second != first and second == svc.process.pid and svc.restarts == 1
        svc.process.kill()  # past max_restarts: not started again, and the client says so
        _wait_for(lambda: not svc._watcher.is_alive())
        monkeypatch.setattr(type(client), "RECONNECT_S", 0.5)
        with pytest.raises(ServiceError, match="unreachable"):
            client.call("pid", [0])
        assert svc.restarts == 1


def test_a_request_without_retry_fails_at_once_when_nothing_listens(tmp_path: Path) -> None:
    """What closing a service sends (a stop request) never waits for a restart that the
    closing supervisor will not make."""
    import time

    from robmrag.serve.inference import ServiceClient

    client = ServiceClient(str(tmp_path / "nobody.sock"), "AF_UNIX", b"k" * 16)
    t0 = time.monotonic()
    with pytest.raises(ServiceError, match="unreachable"):
        client._request(("stop",), retry=False)
    assert time.monotonic() - t0 < ServiceClient.RECONNECT_S / 10


def test_replicas_share_the_workers_out_by_process_id(monkeypatch) -> None:
    """serve.replicas: each process's requests go to replica ``pid % n``, every replica
    answers from its own process, and the stats of all of them add up, batch for batch."""
    from robmrag.serve.inference import ReplicatedClient, ReplicatedService

    with ReplicatedService(lambda i: InferenceService(_pid_parts, max_batch=4), 3) as svc:
        pids = [s.process.pid for s in svc.services]
        assert len(set(pids)) == 3
        client = pickle.loads(pickle.dumps(svc.client()))  # what a worker process receives
        for worker_pid in (30, 31, 32, 33, 35):  # replicas 0, 1, 2, 0, 2
            monkeypatch.setattr(ReplicatedClient, "_pid", staticmethod(lambda p=worker_pid: p))
            assert client.call("pid", [0, 0]) == [pids[worker_pid % 3]] * 2
        monkeypatch.undo()
        per = [r["pid"]["items"] for r in svc.replica_stats()]
        assert per == [4, 2, 4]
        total = svc.stats()["pid"]
        assert total["items"] == 10 and total["batches"] == sum(
            r["pid"]["batches"] for r in svc.replica_stats())
        assert sum(k * v for k, v in total["batch_size_histogram"].items()) == 10
        assert client.stats()["pid"]["items"] == 10  # the client merges the same way
    assert all(not s.process.is_alive() for s in svc.services) or not svc.services


def test_a_replica_that_cannot_start_stops_the_others() -> None:
    from robmrag.serve.inference import ReplicatedService

    started: list[InferenceService] = []

    def make(i: int) -> InferenceService:
        if i == 2:
            raise ServiceError("replica 2: no room")
        started.append(InferenceService(_pid_parts))
        return started[-1]

    with pytest.raises(ServiceError, match="replica 2"):
        ReplicatedService(make, 3)
    assert len(started) == 2 and all(not s.process.is_alive() for s in started)


def _named_pid_parts(only: list | None = None) -> dict:
    """Parts ``a``, ``b`` and ``c``, each answering with its service process's id, those in
    ``only`` where it is given (a method's parts factory; module level: pickled)."""
    return {n: (lambda items: [os.getpid() for _ in items])
            for n in ("a", "b", "c") if only is None or n in only}


def test_part_groups_hold_the_named_parts_apart() -> None:
    from robmrag.serve.inference import part_groups

    names = ("text", "image", "dense", "refine", "generate")
    assert part_groups(names, 4, {}) == [(names, 4)]
    assert part_groups(names, 4, {"generate": 1}) == [(names[:4], 4), (("generate",), 1)]
    # a part the method does not serve is ignored (a baseline has no generator)
    assert part_groups(names[:3], 2, {"generate": 1}) == [(names[:3], 2)]
    assert part_groups(("generate",), 3, {"generate": 2}) == [(("generate",), 2)]


def test_grouped_parts_run_in_their_own_processes_and_route_by_part(monkeypatch) -> None:
    """serve.part_replicas: part ``c`` in one process of its own, ``a`` and ``b`` in two
    copies; each part's requests go to its group (by process id within the group), and the
    stats count each part's items where it ran."""
    from robmrag.serve.inference import (
        GroupedService,
        ReplicatedClient,
        only_parts,
        part_groups,
    )

    def make(names: tuple, _: int) -> InferenceService:
        return InferenceService(only_parts, (_named_pid_parts, names), max_batch=4)

    with GroupedService(make, part_groups(("a", "b", "c"), 2, {"c": 1})) as svc:
        (ab, shared), (c_names, alone) = svc.groups
        assert ab == ("a", "b") and c_names == ("c",) and len(alone.services) == 1
        shared_pids = [s.process.pid for s in shared.services]
        c_pid = alone.services[0].process.pid
        assert len({*shared_pids, c_pid}) == 3
        client = pickle.loads(pickle.dumps(svc.client()))  # what a worker process receives
        assert sorted(client.info()) == ["a", "b", "c"]
        for worker_pid in (40, 41, 43):
            monkeypatch.setattr(ReplicatedClient, "_pid", staticmethod(lambda p=worker_pid: p))
            assert client.call("a", [0]) == [shared_pids[worker_pid % 2]]
            assert client.call("c", [0, 0]) == [c_pid] * 2
        monkeypatch.undo()
        assert client.call("b", [0]) in ([p] for p in shared_pids)
        with pytest.raises(ServiceError, match="no part 'generate'"):
            client.call("generate", [None])
        stats = svc.stats()
        assert {k: v["items"] for k, v in stats.items()} == {"a": 3, "b": 1, "c": 6}
        assert client.stats()["c"]["items"] == 6
        per = svc.items_per_replica()
        assert per["c"] == [6] and sorted(per["a"]) == [1, 2] and sum(per["b"]) == 1
        processes = [s.process for s in svc.services]
    assert len(processes) == 3 and all(not p.is_alive() for p in processes)
