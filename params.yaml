# RobMRAG benchmark parameters. This file is the 'small' profile (profiles/small.yaml);
# profiles/ holds the others. Field docs: robmrag/config.py and robmrag/sim/config.py.

# Shared by every stage. Every trained setting runs once per training seed (base.train_seeds);
# reference_cache: RobMRAG's retrieved, refined references are computed once per observation;
# reports_dir: where metrics, tables, figures go (another data_dir needs its own, e.g. <data_dir>/reports).
base: {profile: small, seed: 0, workers: 2, data_dir: data, backend: process, ray_address: null,
  train_seeds: [0, 1, 2], train_threads: 2, task_timeout_s: 120.0, task_retries: 2,
  reference_cache: true, reports_dir: reports}

# Articulated objects: procedural (all 30 categories) or a PartNet-Mobility folder. split: disjoint holds
# whole structural families of a seen category out of training (robmrag/assets/library.py).
assets: {source: procedural, partnet_root: null, instances_per_category: 12, train_fraction: 0.667, split: disjoint, categories: []}

# Physics and lights of an episode (released protocol values; each part's mass, friction and drag come
# from its asset: robmrag/data/physics.yaml).
scene: {timestep: 0.002, gravity: -9.81, solver_position_iterations: 20, solver_velocity_iterations: 1,
  static_friction: 4.0, dynamic_friction: 4.0, restitution: 0.01, friction_slip_speed: 0.002, ambient: 0.5, settle_still_steps: 250,
  settle_max_steps: 20000, settle_qvel_tol: 0.001, settle_check_every: 50}

# Episode cameras: 336x336, fovy 35, on a sphere in front of the object.
camera:
  width: 336
  height: 336
  fovy_deg: 35.0
  near: 0.01
  far: 100.0
  theta_range: [2.199115, 4.08407]
  phi_range: [0.523599, 1.047198]
  dist_range: [4.5, 5.5]
  reference_diagonal: 2.0
  distance_exponent: 0.0

# How episodes are drawn (their instructed part first) and accepted: by any of the oracles, on that part.
episodes:
  scale_range: [0.7, 1.2]
  yaw_range: [-0.35, 0.35]
  p_closed: 0.8
  p_joint_lower: 0.5
  aff_threshold: 0.6
  normal_noise_mean: -0.01
  normal_noise_std: 0.01
  accept_delta: 0.1
  accept_rel: 0.5
  accept_direction: 0.5
  max_trials: 1
  oracles: [normal, joint]
  min_target_pixels: 30

# How an action is executed: approach, suction on contact, a compliant pull by a hand of bounded force with
# a cup that lets go above its breakaway load (values and where they come from: README, robmrag/sim/config.py);
# success is measured on the instructed part.
rollout:
  mode: follow
  follow_every: 50
  follow_max_load: 0.8
  wait_steps: 2000
  approach_steps: 2000
  contact_wait_steps: 2000
  pull_steps: 2000
  post_pull_wait_steps: 2000
  start_dist: 0.15
  contact_dist: 0.1
  pull_dist: 0.5
  suction_stiffness: 2000.0
  suction_damping: 20.0
  suction_rot_stiffness: 1.7
  suction_break_force: 40.0
  suction_break_torque: 0.6
  suction_check_every: 10
  hand_stiffness: 2000.0
  hand_force_limit: 70.0
  hand_rot_stiffness: 50.0
  hand_torque_limit: 12.0
  hand_mass: 1.0
  gripper_scale: 1.2
  contact_tol: 0.002
  contact_check_every: 5
  flip_with_gt_normal: false
  deltas: [0.01, 0.03, 0.1]
  rel_threshold: 0.5
  direction_threshold: 0.3
  render_final: true
  aia_step: 0.04
  aia_candidates: 6
  aia_cone_deg: 15.0
  aia_probe_steps: 100
  aia_move_steps: 200
  aia_follow: 0.5

# The frozen test episodes (dir null: <data_dir>/testset; a folder: read by every evaluation).
testset: {episodes_per_category: 8, max_candidates_per_episode: 6, dir: null}

# Encoders of retrieval (registry names of robmrag.encoders + settings); the kb stage stores
# their features of every KB record. Field docs: robmrag/kb/config.py.
encoders:
  text: {name: minilm, device: cpu}
  image: {name: efficientnet-lite0, device: cpu}
  dense: {name: efficientnet-lite0, device: cpu}

# The multi-source knowledge base: simulated pulls on train instances of seen categories, plus
# embedded robotic / Internet STAND-INS (2D-only, other style, ext- instances) and optional
# real external cases (external_dir). Field docs: robmrag/kb/config.py.
kb:
  sim_records_per_category: 12
  sim_categories: []
  max_candidates_per_record: 4
  standin_records_per_category: 3
  standin_instances_per_category: 2
  robotic_standin_categories: [Laptop, StorageFurniture, Safe, Kettle, Scissors, WashingMachine]
  internet_standin_categories: [Toilet, Faucet, Oven, Table, Refrigerator, Microwave]
  standin_min_arrow_ratio: 0.15
  external_dir: null
  external_source: internet
  depth_dtype: float16
  dense_dtype: float16
  feature_size: 336
  feature_batch: 16
  browser_per_source: 6
  twin_threshold: 0.1
  dir: null  # null: <data_dir>/kb; a folder: a KB built once, read by every evaluation

# Hierarchical multimodal retrieval: BM25 over sim object names -> dense text (MiniLM) -> cross-source
# below tau_den; visual top-n; Instance Matching Distance (tau_imd in this project's units, mean NN
# L2 of unit dense features). Field docs: robmrag/retrieval/config.py.
retrieval:
  enabled: true
  use_text: true
  use_dense_fallback: true
  use_cross_source: true
  use_cosine: true
  use_imd: true
  top_n: 5
  imd_top_k: 5
  tau_den: 0.7
  tau_imd: 0.598
  imd_reduce: mean
  imd_mask_fraction: 0.5
  foreground: border
  foreground_threshold: 40.0
  sim_sources: [sim]
  external_sources: [robotic, internet, robotic-standin, internet-standin]
  dense_field: instruction
  dense_top_groups: 1
  visual_field: ctc
  bm25_k1: 1.5
  bm25_b: 0.75
  bm25_epsilon: 0.25
  trace_max_candidates: 50

# 3D-aware pose refinement: K rotated views of the lifted reference (k = 0: off).
refine:
  k: 6
  offsets:
  - [-0.3, 0.0]
  - [0.3, 0.0]
  - [0.0, -0.3]
  - [0.0, 0.3]
  - [-0.6, 0.0]
  - [0.6, 0.0]
  - [-0.15, 0.0]
  - [0.15, 0.0]
  - [0.0, -0.15]
  - [0.0, 0.15]
  stride: 2
  backend: auto
  centre: origin

# The MLLM generator (decoding) of the mllm settings. checkpoint null: the embedded model that the
# pretrain stage builds (<data_dir>/pretrain/model); a local Qwen2-VL-class folder instead makes the
# pretrain stage skip. adapter null: the finetune stage's (<data_dir>/finetune/adapter).
# decoding answer_format: greedy decoding kept inside the canonical answer template, the model
# writes the numbers (robmrag/generate/constrained.py); free: unconstrained, as in the paper.
# Field docs: robmrag/generate/config.py.
generator:
  checkpoint: null
  adapter: null
  max_new_tokens: 128
  batch_size: 1
  device: cpu
  dtype: float32
  image_side: null
  attn_implementation: null
  point_scale: auto
  pick: first
  decoding: answer_format

# Generic pretraining of the embedded model on the KB's train sim records: object naming and point
# affordance questions, never a pose (data rules: robmrag/generate/datasets.py). vision: the image side,
# effnet-lite0 (packaged ImageNet weights, frozen, behind a trained projector) or qwen2vl (random ViT);
# validation_instances_per_category: train instances held out of both trainings, on which the
# finetune stage validates the MLLM against the transfer generator (robmrag/generate/validation.py). Small: the xs model;
# pretrain + finetune take about 5 minutes on 2 idle CPU cores.
pretrain:
  model_size: xs
  image_side: 112
  vision: effnet-lite0
  validation_instances_per_category: 1
  vocab_size: 2048
  corpus_prompts: 200
  naming_per_record: 1
  affordance_pos: 2
  affordance_neg: 2
  pos_radius: 0.02
  pos_depth_tol: 0.03
  neg_min_dist: 0.2
  steps: 1000
  batch_size: 8
  lr: 0.001
  warmup_steps: 20
  weight_decay: 0.0
  max_grad_norm: 1.0
  log_every: 1

# LoRA fine-tuning, L = L_MLM + lambda1 L_point + lambda2 L_dir, on references_per_target samples per
# train sim record (its best other-instance references, as retrieved at test time). The embedded model needs LoRA on
# its MLP and lm_head too (EMBEDDED_LORA_TARGETS: its random frozen output layer bounds the logits
# of attention-only adapters); a real Qwen2-VL would use [q_proj, k_proj, v_proj, o_proj].
finetune:
  steps: 900
  batch_size: 2
  lr: 0.001
  warmup_steps: 20
  weight_decay: 0.0
  max_grad_norm: 1.0
  lora_rank: 16
  lora_alpha: 32
  lora_dropout: 0.05
  target_modules: [q_proj, k_proj, v_proj, o_proj, gate_proj, up_proj, down_proj, lm_head]
  lambda1: 1.0
  lambda2: 1.0
  mlm_prob: 0.5
  n_masked: 3
  template_weight: 1.0
  pose_head_hidden: 256
  log_every: 1
  references_per_target: 3
  same_instance_fallback: false
  # the ManipLLM-style adapter (no reference in its prompts): the same steps as the adapter above
  no_reference_steps: 900

# Table 1's settings: zero_shot, zero_shot_mllm (the pretrained-only MLLM: the paper's zero-shot
# row), all, local. zero_shot_generator: transfer (training-free) or mllm (the pretrained-only
# MLLM, never trained on a pose); checkpoint: a zero-shot mllm override only.
evaluate: {zero_shot_generator: transfer, checkpoint: null, n_boot: 1000, workers: null,
  gallery_per_category: 2}

# Table 1's measured baselines (registry names of robmrag/methods; `robmrag methods` lists them), each one
# baseline@<method> stage on the same test episodes as RobMRAG, or a seeded subset of them (small: 4 of
# the 8 per category, the same for every baseline, for the 2-core time budget). Field docs:
# robmrag/evaluate/config.py.
baselines: {methods: [random_pixel, depth_heuristic, random_reference, copy_reference, ram,
    where2act, flowbot3d, manipllm],
  episodes_per_category: 4, subset_seed: 0, options: {}, learn: [where2act, flowbot3d],
  n_boot: 1000, workers: null}

# Table 2 and the top-n / K figure: one DVC stage per item (ablate@<item>), '<group>-<value>' with
# group components (Table 2 top: one generator, components_backbone, with and without references),
# backbones (Table 2 bottom), top_n / k (the sweeps, seen split). Each runs on a fixed, seeded subset of the test episodes (episodes_per_category; the
# sweeps: sweep_episodes_per_category). Field docs: robmrag/evaluate/ablate_config.py.
ablate:
  items: [components-no_retrieval, components-text_cos, components-text_imd, components-text_cos_imd,
    components-full, backbones-transfer, backbones-mllm, backbones-mllm_lora, backbones-qwen2vl,
    top_n-1, top_n-3, top_n-5, top_n-7, top_n-10, k-0, k-2, k-4, k-6, k-8, k-10]
  episodes_per_category: 3
  sweep_episodes_per_category: 2
  categories: []
  subset_seed: 0
  components_backbone: mllm_lora
  sweep_backbone: transfer
  qwen2vl_checkpoint: null
  qwen2vl_adapter: null
  n_boot: 1000
  workers: null

# The paper's tables and figures from the rows of evaluate and ablate (robmrag/report/config.py).
report: {delta: 0.01, denominator: strict, n_boot: 1000, paper_results: robmrag/data/paper_results.yaml}

# Where the evaluations run a method's neural parts (robmrag/serve): in_worker (each simulation
# worker its own; fastest on CPU) or service (one per machine, batching the workers' requests: a
# spawned process, or a Ray actor holding `gpus` GPUs under base.backend ray; `replicas` copies of it,
# each serving its share of the workers: its CPU work side by side; `part_replicas` holds the named
# parts apart, in copies of their own, e.g. {generate: 1}: one MLLM for every worker). Same rows
# either way.
serve: {mode: in_worker, max_batch: 16, max_wait_ms: 5.0, gpus: auto, threads: null, replicas: 1,
  part_replicas: {}}
