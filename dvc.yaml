# The RobMRAG benchmark pipeline. Each stage executes one notebook through the project's
# papermill runner (robmrag/nb.py) with its params.yaml sections; see README.md.
stages:
  assets:
    cmd: python -m robmrag.nb assets
    deps:
      - notebooks/10_assets.py
      - robmrag/assets
      - robmrag/data/categories.yaml
      - robmrag/sim
      - robmrag/stages/assets.py
      - robmrag/report/gallery.py
      - robmrag/config.py
    params:
      - base
      - assets
      - scene
      - camera
      - episodes
      - rollout
    outs:
      - data/assets
      - reports/figures/assets_gallery.png:
          cache: false
    metrics:
      - reports/metrics/assets.json:
          cache: false

  testset:
    cmd: python -m robmrag.nb testset
    deps:
      - notebooks/20_testset.py
      - data/assets
      - robmrag/stages/testset.py
      - robmrag/sim
      - robmrag/assets
      - robmrag/parallel.py
      - robmrag/config.py
    params:
      - base
      - assets
      - scene
      - camera
      - episodes
      - rollout
      - testset
    outs:
      - data/testset:
          persist: true
      - reports/figures/testset_samples.png:
          cache: false
    metrics:
      - reports/metrics/testset.json:
          cache: false

  kb:
    cmd: python -m robmrag.nb kb
    deps:
      - notebooks/30_kb.py
      - data/assets
      - robmrag/kb
      - robmrag/stages/kb.py
      - robmrag/stages/testset.py
      - robmrag/sim
      - robmrag/assets
      - robmrag/encoders
      - robmrag/parallel.py
      - robmrag/progress.py
      - robmrag/config.py
    params:
      - base
      - assets
      - scene
      - camera
      - episodes
      - rollout
      - encoders
      - kb
    outs:
      - data/kb:
          persist: true
      - reports/figures/kb_browser.png:
          cache: false
    metrics:
      - reports/metrics/kb.json:
          cache: false

  evaluate:
    foreach:
      - zero_shot
    do:
      cmd: python -m robmrag.nb evaluate --item setting=${item}
      deps:
        - notebooks/40_evaluate.py
        - data/testset
        - data/kb
        - robmrag/evaluate
        - robmrag/stages/evaluate.py
        - robmrag/retrieval
        - robmrag/refine
        - robmrag/generate
        - robmrag/encoders
        - robmrag/sim
        - robmrag/parallel.py
        - robmrag/config.py
      params:
        - base
        - scene
        - camera
        - episodes
        - rollout
        - encoders
        - retrieval
        - refine
        - evaluate
      outs:
        - data/evaluate/${item}:
            persist: true
        - reports/tables/evaluate_${item}.md:
            cache: false
      metrics:
        - reports/metrics/evaluate_${item}.json:
            cache: false
