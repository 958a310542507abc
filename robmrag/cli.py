"""The ``robmrag`` command line.

- ``robmrag stage STAGE``: run one pipeline stage's notebook (what ``dvc repro`` calls).
- ``robmrag bench [sim|retrieval|refine|scaling|faults]``: one JSON line per bench (the first
  three by default); ``faults`` is a soak run that kills workers while episodes run.
- ``robmrag categories``: the 30 categories and their split.
- ``robmrag methods``: the registered methods with what each stands in for, RobMRAG's
  registered pose generators and ranking levels.
"""

from __future__ import annotations

import argparse
import json
import sys


def _cmd_stage(args: argparse.Namespace) -> None:
    from robmrag.nb import main as nb_main

    nb_main([args.stage, "--params", args.params])


def _cmd_categories(_: argparse.Namespace) -> None:
    from robmrag.assets.categories import all_categories

    for c in all_categories():
        print(f"{c.index:2d} {c.name:17s} {c.split:6s} parts={','.join(c.parts)}")


def _cmd_methods(_: argparse.Namespace) -> None:
    from robmrag.generate.registry import POSE_GENERATORS
    from robmrag.methods import list_methods
    from robmrag.retrieval.levels import RANKING_LEVELS

    for e in list_methods():
        print(f"{e.name:17s} {'trained' if e.trained else 'training-free':13s} {e.summary}")
        print(f"{'':17s} stands in for: {e.stands_in_for}; differs: {e.differs}")
    print("\nrobmrag's pose generators (evaluate.zero_shot_generator, ablate backbones):")
    for g in POSE_GENERATORS.values():
        print(f"  {g.name:15s} {'fine-tuned' if g.fine_tuned else 'zero-shot':11s} {g.label}")
    print("robmrag's ranking levels, in order (after the textual level): "
          + ", ".join(f"{lv.name} ({lv.switch})" for lv in RANKING_LEVELS.values()))


def _cmd_bench(args: argparse.Namespace) -> None:
    whats = ["sim", "retrieval", "refine"] if args.what == "all" else [args.what]
    # output paths given on the command line; each bench has its own defaults
    paths = {k: v for k, v in (("figure", args.figure), ("metrics", args.metrics)) if v}
    for what in whats:
        if what == "scaling":
            from robmrag.benchmarks import bench_scaling_cli

            result = bench_scaling_cli(params_file=args.params, n_per_category=args.n,
                                       workers=tuple(args.workers_list), **paths)
        elif what == "sim":
            from robmrag.benchmarks import bench_sim_cli

            result = bench_sim_cli(params_file=args.params, n_per_category=args.n,
                                   workers=args.workers, fresh=args.fresh)
        elif what == "faults":
            from robmrag.benchmarks import bench_faults_cli

            result = bench_faults_cli(params_file=args.params, n_per_category=args.n,
                                      workers=args.workers, kill_every_s=args.kill_every,
                                      **{k: v for k, v in paths.items() if k == "metrics"})
        elif what == "retrieval":
            from robmrag.benchmarks import bench_retrieval_cli

            result = bench_retrieval_cli(params_file=args.params, **paths)
        else:
            from robmrag.benchmarks import bench_refine_cli

            result = bench_refine_cli()
        print(json.dumps({"bench": what, **result}, sort_keys=True, default=str), flush=True)


def _cmd_serve(args: argparse.Namespace) -> None:
    import os

    from robmrag.serve.openai_server import build_server

    adapters = dict(a.split("=", 1) for a in args.adapter)
    key = os.environ.get(args.api_key_env) if args.api_key_env else None
    server = build_server(args.checkpoint, adapters, name=args.name, host=args.host,
                          port=args.port, api_key=key, device=args.device)
    print(f"robmrag serve: {sorted(server.models)} at {server.url}"
          + (f" (API key from ${args.api_key_env})" if key else ""), flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        server.stop()


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``robmrag`` console script."""
    ap = argparse.ArgumentParser(prog="robmrag", description="RobMRAG benchmark tools")
    sub = ap.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("stage", help="run one pipeline stage notebook")
    st.add_argument("stage")
    st.add_argument("--params", default="params.yaml")
    st.set_defaults(func=_cmd_stage)
    ca = sub.add_parser("categories", help="list the 30 categories")
    ca.set_defaults(func=_cmd_categories)
    me = sub.add_parser("methods", help="list the registered methods (RobMRAG and the baselines)")
    me.set_defaults(func=_cmd_methods)
    be = sub.add_parser("bench", help="benchmarks; each prints one JSON line")
    be.add_argument("what", nargs="?", default="all", choices=["all", "sim", "retrieval", "refine", "scaling", "faults"])
    be.add_argument("--params", default="params.yaml")
    be.add_argument("--n", type=int, default=4, help="episodes per category")
    be.add_argument("--workers", type=int, default=2)
    be.add_argument("--fresh", type=int, default=4,
                    help="episodes to time as a fresh process each (the released harness)")
    be.add_argument("--workers-list", type=int, nargs="+", default=[1, 2],
                    help="worker counts of 'scaling' (episodes/s against workers)")
    be.add_argument("--kill-every", type=float, default=30.0,
                    help="'faults': seconds between worker kills (keep it above a worker's "
                         "start-up, about 17 s on 2 cores: kills faster than that never let "
                         "a replacement finish an episode)")
    be.add_argument("--figure", default=None,
                    help="where 'scaling' / 'retrieval' draw their figure (default "
                         "reports/figures/sim_scaling.png / retrieval_scaling.png)")
    be.add_argument("--metrics", default=None,
                    help="where 'scaling' / 'retrieval' write their JSON (default "
                         "reports/metrics/bench_scaling.json / bench_retrieval.json)")
    be.set_defaults(func=_cmd_bench)
    sv = sub.add_parser("serve", help="an OpenAI-compatible server over a local MLLM checkpoint "
                                      "(loopback; LoRA adapters by name)")
    sv.add_argument("--checkpoint", required=True, help="e.g. data/pretrain/seed0/model")
    sv.add_argument("--adapter", action="append", default=[], metavar="NAME=FOLDER",
                    help="a LoRA adapter served as model NAME (repeatable)")
    sv.add_argument("--name", default="robmrag-base", help="the base model's served name")
    sv.add_argument("--host", default="127.0.0.1")
    sv.add_argument("--port", type=int, default=8000)
    sv.add_argument("--device", default="cpu")
    sv.add_argument("--api-key-env", default=None,
                    help="environment variable holding the key requests must carry")
    sv.set_defaults(func=_cmd_serve)
    args = ap.parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    main(sys.argv[1:])
