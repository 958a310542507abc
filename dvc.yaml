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
