"""An evaluation's inference service: a method's neural parts in one place for all its workers.

With ``serve.mode: service`` (:class:`robmrag.serve.config.ServeConfig`), :func:`method_service`
starts one service holding the method's ``parts`` (its registry entry's, e.g.
:func:`robmrag.evaluate.method.robmrag_parts`) before the evaluation's workers start, and gives
the workers a client: each builds the method with ``service=client`` and keeps only the
simulator and the method's light bookkeeping. Under ``base.backend: process`` the service is one
spawned process (:class:`robmrag.serve.inference.InferenceService`), under ``ray`` one Ray actor
holding ``serve.gpus`` GPUs (:class:`robmrag.serve.inference.RayInferenceService`). With
``serve.replicas: n`` there are ``n`` such copies, each serving its share of the workers
(:class:`robmrag.serve.inference.ReplicatedService`).

A method without parts, or ``serve.mode: in_worker``, gets no service: every worker builds its
own parts (the default; on CPU it is faster, README § Parallelism). The service's per-part
statistics (batch sizes reached, median call and queueing times) are written beside the rows
as ``service.json`` when the evaluation ends.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: Row fields that are times (of a run, or of its round trips to a service) or name the
#: backends: what differs between the in-worker and the served rows of the same episodes.
TIMING_MARKS = ("_ms", "wall_s", "trial_s")
BACKEND_FIELDS = ("backends", "reference_cache")


def _missing_as_none(v: Any) -> Any:
    return None if isinstance(v, float) and v != v else v  # NaN (a missing field in a frame)


def comparable_row(row: dict) -> dict:
    """An evaluation row without its times and backend names (nested dicts too), missing
    values (NaN in a frame) as ``None``: the in-worker and the served rows of an episode are
    equal in everything else."""
    out: dict = {}
    for k, v in row.items():
        if any(t in k for t in TIMING_MARKS) or k in BACKEND_FIELDS:
            continue
        out[k] = ({kk: _missing_as_none(vv) for kk, vv in v.items()
                   if not any(t in kk for t in TIMING_MARKS)}
                  if isinstance(v, dict) else _missing_as_none(v))
    return out


def serves(P: Any, spec: Any) -> bool:
    """Whether an evaluation of ``spec`` under ``P`` runs the method's parts in a service."""
    from robmrag.methods import get_method

    return P.serve.mode == "service" and get_method(spec.method).parts is not None


@contextmanager
def method_service(P: Any, spec: Any, workers: int,
                   stats_path: str | Path | None = None) -> Iterator[Any]:
    """The client of a service holding ``spec``'s method parts, or ``None`` (no service: see
    :func:`serves`). The service ends with the block; its statistics go to ``stats_path``."""
    if not serves(P, spec):
        yield None
        return
    from robmrag.methods import get_method
    from robmrag.parallel import threads_per_worker
    from robmrag.serve.inference import (
        GroupedService,
        InferenceService,
        RayInferenceService,
        only_parts,
        part_groups,
    )

    entry = get_method(spec.method)
    S = P.serve
    threads = S.threads or threads_per_worker(workers)
    common = {"max_batch": S.max_batch, "max_wait_s": S.max_wait_ms / 1000.0,
              "torch_threads": threads}
    n = S.replicas
    groups = part_groups(entry.part_names(P, spec), n, S.part_replicas)
    copies = sum(c for _, c in groups)
    ray = P.base.backend == "ray"

    def make(names: tuple[str, ...], _: int) -> Any:
        args = (entry.parts, names, P, spec)
        if ray:
            return RayInferenceService(only_parts, args, gpus=S.gpus,
                                       ray_address=P.base.ray_address, local_cpus=workers,
                                       gpu_fraction=1.0 / copies, **common)
        return InferenceService(only_parts, args, **common)

    svc = GroupedService(make, groups)
    where = "; ".join(
        f"{', '.join(names)}: " + (f"{len(g.services)} Ray actor(s) holding "
                                   f"{g.services[0].gpus / copies:g} GPU(s) each" if ray
                                   else "process " + ", ".join(str(s.process.pid)
                                                               for s in g.services))
        for names, g in svc.groups)
    with svc:
        client = svc.client()
        info = client.info()
        listed = ", ".join(f"{k} [{v.get('device', '?')}]" for k, v in info.items())
        print(f"serve[{spec.name}]: parts {listed} in {where}, for {workers} worker(s); batches "
              f"of at most {S.max_batch}, waiting {S.max_wait_ms:g} ms", flush=True)
        try:
            yield client
        finally:
            stats = svc.stats()
            print("serve[" + spec.name + "]: " + "; ".join(
                f"{k} {v['items']} items in {v['batches']} batches (mean "
                f"{v['items'] / max(v['batches'], 1):.2f}, max {v['batch_size_max']}; median "
                f"call {v['call_ms_median']} ms)" for k, v in stats.items()),
                flush=True)
            if stats_path is not None:
                Path(stats_path).write_text(json.dumps(
                    {"where": where, "workers": workers, "serve": {
                        "max_batch": S.max_batch, "max_wait_ms": S.max_wait_ms,
                        "torch_threads": threads, "replicas": n,
                        "part_replicas": dict(S.part_replicas)},
                     "groups": [{"parts": list(names), "copies": len(g.services)}
                                for names, g in svc.groups],
                     "info": info, "parts": stats,
                     # how the workers' items were shared out among each part's copies
                     "items_per_replica": svc.items_per_replica(),
                     # a restarted process's stats are its own (InferenceService._watch)
                     "restarts": getattr(svc, "restarts", None)},
                    indent=2, default=str) + "\n")
