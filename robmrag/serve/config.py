"""The ``serve`` section of ``params.yaml``: where an evaluation runs a method's neural parts."""

from __future__ import annotations

from dataclasses import dataclass, field

from robmrag.errors import ConfigError

#: ``serve.mode`` values.
MODES = ("in_worker", "service")


@dataclass(frozen=True)
class ServeConfig:
    """Where the evaluations run a method's neural parts (:mod:`robmrag.serve.method`).

    Attributes:
        mode: ``in_worker``: every simulation worker builds its own encoders, refinement and
            generator (the default: on CPU each worker computes on its own cores and nothing is
            sent between processes, which is faster there). ``service``: one inference service
            per machine holds them (a spawned process under ``base.backend: process``, a Ray
            actor holding :attr:`gpus` GPUs under ``ray``) and batches the workers' concurrent
            requests; the workers keep only the simulator. The rows are the same either way.
        max_batch: The most items one call of a served part gets.
        max_wait_ms: How long a served batch waits for more items after its first.
        gpus: GPUs the Ray actor holds (``auto``: 1 where the cluster has a GPU, else 0); read
            only with ``mode: service`` under ``base.backend: ray``.
        threads: torch threads of the service process; ``null`` gives it a worker's share of the
            cores (:func:`robmrag.parallel.threads_per_worker`), so that a served batch of one
            item gives the worker's bits.
        replicas: Copies of the service on the machine, each holding every part and serving
            its share of the workers (:class:`robmrag.serve.inference.ReplicatedService`; under
            Ray each actor asks for ``1 / replicas`` of :attr:`gpus`). One service process
            does its CPU work (preprocessing, the refinement's reconstruction and matching) on
            one interpreter; replicas do it side by side, for one copy of the parts (GPU
            memory) each and smaller batches. The rows are the same for any count.
        part_replicas: Parts held apart from the others, by name, in that many copies of their
            own (``{generate: 1}``: one MLLM per GPU, batching every worker's requests, while
            the encoders and the refinement stay in :attr:`replicas` copies): a 7B generator
            in every replica is one copy of its weights per replica. A name the method does
            not serve is ignored (the baselines have no ``generate``); ``{}``: every part in
            every replica. The rows are the same for any split.
    """

    mode: str = "in_worker"
    max_batch: int = 16
    max_wait_ms: float = 5.0
    gpus: int | str = "auto"
    threads: int | None = None
    replicas: int = 1
    part_replicas: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Validate the values (``ConfigError`` naming the key)."""
        if self.mode not in MODES:
            raise ConfigError("serve.mode", f"one of {', '.join(MODES)}", got=self.mode)
        if isinstance(self.max_batch, bool) or not isinstance(self.max_batch, int) \
                or self.max_batch < 1:
            raise ConfigError("serve.max_batch", "an integer >= 1", got=self.max_batch)
        if not (isinstance(self.max_wait_ms, int | float) and self.max_wait_ms >= 0):
            raise ConfigError("serve.max_wait_ms", "a number of milliseconds >= 0",
                              got=self.max_wait_ms)
        if self.gpus != "auto" and (isinstance(self.gpus, bool) or not isinstance(self.gpus, int)
                                    or self.gpus < 0):
            raise ConfigError("serve.gpus", "'auto' or an integer >= 0", got=self.gpus)
        if self.threads is not None and (isinstance(self.threads, bool)
                                         or not isinstance(self.threads, int) or self.threads < 1):
            raise ConfigError("serve.threads", "null or an integer >= 1", got=self.threads)
        if isinstance(self.replicas, bool) or not isinstance(self.replicas, int) \
                or self.replicas < 1:
            raise ConfigError("serve.replicas", "an integer >= 1", got=self.replicas)
        for part, copies in self.part_replicas.items():
            if not isinstance(part, str) or isinstance(copies, bool) \
                    or not isinstance(copies, int) or copies < 1:
                raise ConfigError(f"serve.part_replicas.{part}",
                                  "a part name mapped to an integer >= 1", got=copies)
