"""The inference service (robmrag.serve.inference) on CPU: the params' real encoders in one
spawned process, served to clients, batched across concurrent callers."""

from __future__ import annotations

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
def local(encoders_cfg: dict) -> dict:
    """The same parts in this process (the in-worker path)."""
    return encoder_parts(encoders_cfg)


@pytest.fixture(scope="module")
def service(encoders_cfg: dict):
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
