# The RobMRAG benchmark pipeline. Each stage executes one notebook through the project's
# papermill runner (robmrag/nb.py) with its params.yaml sections; see README.md.
stages:
  assets:
    cmd: python -m robmrag.nb assets
    deps:
      - notebooks/10_assets.py
      - robmrag/errors.py
      - robmrag/report/__init__.py
      - robmrag/stages/__init__.py
      - robmrag/assets
      - robmrag/data/categories.yaml
      - robmrag/sim
      - robmrag/stages/assets.py
      - robmrag/report/gallery.py
      - robmrag/plotting.py
      - robmrag/config.py
    params:
      - base
      - assets
      - scene
      - camera
      - episodes
      - rollout
    outs:
      - ${base.data_dir}/assets
      - ${base.reports_dir}/figures/assets_gallery.png:
          cache: false
      - ${base.reports_dir}/metrics/assets.json:
          cache: false

  testset:
    cmd: python -m robmrag.nb testset
    deps:
      - notebooks/20_testset.py
      - robmrag/errors.py
      - robmrag/progress.py
      - robmrag/stages/__init__.py
      - ${base.data_dir}/assets
      - robmrag/stages/testset.py
      - robmrag/sim
      - robmrag/assets
      - robmrag/parallel.py
      - robmrag/runlog.py
      - robmrag/plotting.py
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
      - ${base.data_dir}/testset:
          persist: true
      - ${base.reports_dir}/figures/testset_samples.png:
          cache: false
      - ${base.reports_dir}/metrics/testset.json:
          cache: false

  kb:
    cmd: python -m robmrag.nb kb
    deps:
      - notebooks/30_kb.py
      - robmrag/errors.py
      - robmrag/stages/__init__.py
      - ${base.data_dir}/assets
      - robmrag/kb
      - robmrag/stages/kb.py
      - robmrag/stages/testset.py
      - robmrag/sim
      - robmrag/assets
      - robmrag/encoders
      - robmrag/parallel.py
      - robmrag/runlog.py
      - robmrag/progress.py
      - robmrag/plotting.py
      - robmrag/config.py
      - robmrag/volatile.py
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
      - ${base.data_dir}/kb:
          persist: true
      - ${base.reports_dir}/figures/kb_browser.png:
          cache: false
      - ${base.reports_dir}/metrics/kb.json:
          cache: false

  split:
    cmd: python -m robmrag.nb split
    deps:
      - notebooks/32_split.py
      - robmrag/errors.py
      - robmrag/stages/__init__.py
      - ${base.data_dir}/assets
      - ${base.data_dir}/testset
      - ${base.data_dir}/kb
      - robmrag/stages/split.py
      - robmrag/stages/testset.py
      - robmrag/kb
      - robmrag/assets
      - robmrag/encoders
      - robmrag/retrieval
      - robmrag/sim
      - robmrag/parallel.py
      - robmrag/runlog.py
      - robmrag/progress.py
      - robmrag/plotting.py
      - robmrag/config.py
      - robmrag/volatile.py
    params:
      - base
      - assets
      - encoders
      - kb
      - retrieval
      - testset
    outs:
      - ${base.reports_dir}/figures/split.png:
          cache: false
      - ${base.reports_dir}/metrics/split.json:
          cache: false

  pretrain:
    cmd: python -m robmrag.nb pretrain
    deps:
      - notebooks/33_pretrain.py
      - robmrag/assets
      - robmrag/encoders
      - robmrag/errors.py
      - robmrag/refine
      - robmrag/report/__init__.py
      - robmrag/report/rows.py
      - robmrag/retrieval
      - robmrag/sim
      - robmrag/stages/__init__.py
      - ${base.data_dir}/kb
      - ${base.data_dir}/assets/index.csv
      - ${base.data_dir}/testset/episodes.jsonl
      - robmrag/generate
      - robmrag/stages/pretrain.py
      - robmrag/kb
      - robmrag/progress.py
      - robmrag/plotting.py
      - robmrag/config.py
      - robmrag/volatile.py
    params:
      - base
      - generator
      - pretrain
    outs:
      - ${base.data_dir}/pretrain
      - ${base.reports_dir}/figures/pretrain_loss.png:
          cache: false
      - ${base.reports_dir}/metrics/pretrain.json:
          cache: false

  finetune:
    cmd: python -m robmrag.nb finetune
    deps:
      - notebooks/36_finetune.py
      - robmrag/assets
      - robmrag/errors.py
      - robmrag/report/__init__.py
      - robmrag/report/rows.py
      - robmrag/sim
      - robmrag/stages/__init__.py
      - ${base.data_dir}/kb
      - ${base.data_dir}/pretrain
      - ${base.data_dir}/assets/index.csv
      - ${base.data_dir}/testset/episodes.jsonl
      - robmrag/generate
      - robmrag/stages/finetune.py
      - robmrag/stages/pretrain.py
      - robmrag/kb
      - robmrag/retrieval
      - robmrag/refine
      - robmrag/encoders
      - robmrag/evaluate
      - robmrag/parallel.py
      - robmrag/runlog.py
      - robmrag/progress.py
      - robmrag/plotting.py
      - robmrag/config.py
      - robmrag/volatile.py
    params:
      - base
      - scene
      - camera
      - episodes
      - rollout
      - encoders
      - retrieval
      - generator
      - finetune
    outs:
      - ${base.data_dir}/finetune
      - ${base.reports_dir}/figures/finetune_losses.png:
          cache: false
      - ${base.reports_dir}/figures/finetune_validation.png:
          cache: false
      - ${base.reports_dir}/metrics/finetune.json:
          cache: false

  # One stage per Table 1 setting, each with its own extra dependency: zero_shot the KB (with
  # evaluate.zero_shot_generator: mllm it also reads data/pretrain: run `dvc repro pretrain`
  # first), zero_shot_mllm the pretrained-only MLLM, all the fine-tuned adapter, local the rows
  # of all (no new rollouts).
  evaluate:
    foreach:
      zero_shot: {dep: data/kb}
      zero_shot_mllm: {dep: data/pretrain}
      all: {dep: data/finetune}
      local: {dep: data/evaluate/all}
    do:
      cmd: python -m robmrag.nb evaluate --item setting=${key}
      deps:
        - notebooks/40_evaluate.py
        - robmrag/assets
        - robmrag/errors.py
        - robmrag/kb
        - robmrag/methods
        - robmrag/serve
        - robmrag/progress.py
        - robmrag/report/__init__.py
        - robmrag/report/rows.py
        - robmrag/stages/__init__.py
        - ${base.data_dir}/testset
        - ${base.data_dir}/kb
        - ${item.dep}
        - robmrag/evaluate
        - robmrag/stages/evaluate.py
        - robmrag/retrieval
        - robmrag/refine
        - robmrag/generate
        - robmrag/encoders
        - robmrag/sim
        - robmrag/parallel.py
        - robmrag/runlog.py
        - robmrag/plotting.py
        - robmrag/config.py
        - robmrag/volatile.py
      params:
        - base
        - scene
        - camera
        - episodes
        - rollout
        - encoders
        - retrieval
        - refine
        - generator
        - evaluate
        - serve
      outs:
        - ${base.data_dir}/evaluate/${key}:
            persist: true
        - ${base.reports_dir}/tables/evaluate_${key}.md:
            cache: false
        - ${base.reports_dir}/metrics/evaluate_${key}.json:
            cache: false

  # The learned baselines (baselines.learn): data from train instances of seen categories, one
  # network per training seed.
  learn:
    foreach: ${baselines.learn}
    do:
      cmd: python -m robmrag.nb learn --item name=${item}
      deps:
        - notebooks/38_learn.py
        - ${base.data_dir}/assets
        - robmrag/stages/__init__.py
        - robmrag/stages/learn.py
        - robmrag/encoders
        - robmrag/evaluate
        - robmrag/kb
        - robmrag/refine
        - robmrag/retrieval
        - robmrag/methods
        - robmrag/sim
        - robmrag/assets
        - robmrag/generate
        - robmrag/report/__init__.py
        - robmrag/report/rows.py
        - robmrag/errors.py
        - robmrag/parallel.py
        - robmrag/progress.py
        - robmrag/runlog.py
        - robmrag/plotting.py
        - robmrag/config.py
        - robmrag/volatile.py
      params:
        - base
        - scene
        - camera
        - episodes
        - rollout
        - baselines
      outs:
        - ${base.data_dir}/learned/${item}
        - ${base.reports_dir}/figures/learn_${item}.png:
            cache: false
        - ${base.reports_dir}/metrics/learn_${item}.json:
            cache: false

  # Table 1's measured baselines: one stage per baselines.methods entry (a method of the
  # registry, robmrag/methods), on the same test episodes as RobMRAG.
  baseline:
    foreach: ${baselines.methods}
    do:
      cmd: python -m robmrag.nb baseline --item name=${item}
      deps:
        - notebooks/45_baseline.py
        - ${base.data_dir}/learned
        - robmrag/errors.py
        - robmrag/progress.py
        - robmrag/report/__init__.py
        - robmrag/report/rows.py
        - robmrag/stages/__init__.py
        - ${base.data_dir}/testset
        - ${base.data_dir}/kb
        - robmrag/methods
        - robmrag/serve
        - robmrag/evaluate
        - robmrag/stages/baseline.py
        - robmrag/stages/ablate.py
        - robmrag/stages/evaluate.py
        - robmrag/retrieval
        - robmrag/refine
        - robmrag/generate
        - robmrag/encoders
        - robmrag/sim
        - robmrag/kb
        - robmrag/assets
        - robmrag/data/categories.yaml
        - robmrag/parallel.py
        - robmrag/runlog.py
        - robmrag/plotting.py
        - robmrag/config.py
        - robmrag/volatile.py
      params:
        - base
        - scene
        - camera
        - episodes
        - rollout
        - encoders
        - retrieval
        - refine
        - generator
        - baselines
        - serve
      outs:
        - ${base.data_dir}/baselines/${item}:
            persist: true
        - ${base.reports_dir}/metrics/baseline_${item}.json:
            cache: false

  # Table 2's rows and the top-n / K sweeps: one stage per ablate.items entry (<group>-<value>,
  # see robmrag/evaluate/ablate_config.py), each on a fixed, seeded subset of the test episodes.
  # The MLLM items (components-no_retrieval, backbones-mllm / mllm_lora) read data/pretrain and
  # data/finetune, so every item depends on them; a transfer item re-run by a new model resumes
  # from its rows (their fingerprint does not include the model) in seconds.
  ablate:
    foreach: ${ablate.items}
    do:
      cmd: python -m robmrag.nb ablate --item name=${item}
      deps:
        - notebooks/50_ablate.py
        - robmrag/assets
        - robmrag/errors.py
        - robmrag/kb
        - robmrag/methods
        - robmrag/serve
        - robmrag/progress.py
        - robmrag/report/__init__.py
        - robmrag/report/rows.py
        - robmrag/stages/__init__.py
        - robmrag/stages/evaluate.py
        - ${base.data_dir}/testset
        - ${base.data_dir}/kb
        - ${base.data_dir}/pretrain
        - ${base.data_dir}/finetune
        - ${base.data_dir}/evaluate/zero_shot
        - ${base.data_dir}/evaluate/all
        - ${base.data_dir}/baselines
        - robmrag/evaluate
        - robmrag/stages/ablate.py
        - robmrag/retrieval
        - robmrag/refine
        - robmrag/generate
        - robmrag/encoders
        - robmrag/sim
        - robmrag/data/categories.yaml
        - robmrag/parallel.py
        - robmrag/runlog.py
        - robmrag/plotting.py
        - robmrag/config.py
        - robmrag/volatile.py
      params:
        - base
        - scene
        - camera
        - episodes
        - rollout
        - encoders
        - retrieval
        - refine
        - generator
        - evaluate
        - baselines
        - ablate
        - serve
      outs:
        - ${base.data_dir}/ablate/${item}:
            persist: true
        - ${base.reports_dir}/metrics/ablate_${item}.json:
            cache: false

  # The paper's tables and figures from the rows of every evaluate and ablate stage (data files
  # only), and the reader's page reports/report.html (no code: styled tables, figures, gallery).
  report:
    cmd: python -m robmrag.nb report
    deps:
      - notebooks/90_report.py
      - robmrag/assets
      - robmrag/errors.py
      - robmrag/generate
      - robmrag/sim
      - robmrag/stages/__init__.py
      - ${base.data_dir}/evaluate/zero_shot
      - ${base.data_dir}/evaluate/zero_shot_mllm
      - ${base.data_dir}/evaluate/all
      - ${base.data_dir}/evaluate/local
      - ${base.data_dir}/ablate
      - ${base.data_dir}/baselines
      - ${base.data_dir}/testset/episodes.jsonl
      - robmrag/encoders
      - robmrag/kb
      - robmrag/retrieval
      - robmrag/parallel.py
      - robmrag/progress.py
      - robmrag/refine
      - robmrag/report
      - robmrag/stages/report.py
      - robmrag/evaluate
      - robmrag/assets/categories.py
      - robmrag/data/categories.yaml
      - robmrag/data/paper_results.yaml
      - robmrag/nb.py
      - robmrag/plotting.py
      - robmrag/config.py
      - robmrag/volatile.py
      - ${base.reports_dir}/figures/assets_gallery.png
      - ${base.reports_dir}/figures/testset_samples.png
      - ${base.reports_dir}/figures/kb_browser.png
      - ${base.reports_dir}/figures/pretrain_loss.png
      - ${base.reports_dir}/figures/finetune_losses.png
      - ${base.reports_dir}/figures/finetune_validation.png
      - ${base.data_dir}/finetune
    params:
      - base
      - ablate
      - baselines
      - report
    outs:
      - ${base.reports_dir}/tables/table1.md:
          cache: false
      - ${base.reports_dir}/tables/table1.tex:
          cache: false
      - ${base.reports_dir}/tables/table1.csv:
          cache: false
      - ${base.reports_dir}/tables/table1_averages.csv:
          cache: false
      - ${base.reports_dir}/tables/table2.md:
          cache: false
      - ${base.reports_dir}/tables/table2.tex:
          cache: false
      - ${base.reports_dir}/tables/table2.csv:
          cache: false
      - ${base.reports_dir}/tables/sweeps.md:
          cache: false
      - ${base.reports_dir}/tables/sweeps.tex:
          cache: false
      - ${base.reports_dir}/tables/sweeps.csv:
          cache: false
      - ${base.reports_dir}/tables/outcomes.md:
          cache: false
      - ${base.reports_dir}/tables/failures.csv:
          cache: false
      - ${base.reports_dir}/figures/ablation_topn_k.png:
          cache: false
      - ${base.reports_dir}/report.html:
          cache: false
      - ${base.reports_dir}/figures/per_category.png:
          cache: false
      - ${base.reports_dir}/figures/gallery_zero_shot.png:
          cache: false
      - ${base.reports_dir}/figures/gallery_all.png:
          cache: false
      - ${base.reports_dir}/metrics/report.json:
          cache: false
      - ${base.reports_dir}/plots:
          cache: false
    # the headline numbers that `dvc metrics show` / `dvc metrics diff` print (every stage's
    # detailed metrics file above is a plain output: reports/metrics/<stage>.json)
    metrics:
      - ${base.reports_dir}/metrics/summary.json:
          cache: false

# `dvc plots show` / `dvc plots diff`: the sweeps, the per-category results and the loss curves
# (data the report, pretrain, finetune and learn stages write).
plots:
  - ASR vs top-n (seen split, sweep backbone):
      template: linear
      x: value
      y:
        reports/plots/sweep_top_n.csv: asr
      x_label: top-n
      y_label: ASR (%)
  - ASR vs K (seen split, sweep backbone):
      template: linear
      x: value
      y:
        reports/plots/sweep_k.csv: asr
      x_label: K
      y_label: ASR (%)
  - ASR per category (RobMRAG zero-shot and All, seed means):
      template: bar_horizontal
      x:
        reports/plots/per_category.csv: zero_shot
      y:
        reports/plots/per_category.csv: category
      x_label: ASR (%)
  - Pretraining loss (seed 0):
      template: linear
      x: step
      y:
        data/pretrain/seed0/log.csv: loss
  - Fine-tuning loss (seed 0, All adapter):
      template: linear
      x: step
      y:
        data/finetune/seed0/log.csv: [loss, loss_mlm, loss_pose]
  - Learned baselines' loss (seed 0):
      template: linear
      x: step
      y:
        data/learned/where2act/seed0/log.csv: loss
        data/learned/flowbot3d/seed0/log.csv: loss
