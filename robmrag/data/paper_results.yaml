# Numbers REPORTED IN THE PAPER (RobMRAG, seeds/000_703df39bd7599a39.txt), transcribed from its
# LaTeX. ASR in %. Reports show them beside the measured rows, labelled, never mixed with them.
#
# Table 1 ("tab:results"): the paper's header shows category icons only; the columns are mapped
# in the RobMRAG order of robmrag/data/categories.yaml (the released cal_test_mani_succ_rate.py
# order), the first table block holding the first 16 seen categories, the second the last 4 seen,
# the seen AVG, the 10 unseen and the unseen AVG. The mapping matches the text for Laptop (96.08),
# Pliers (32.00), Table (82.75), Scissors (17.84) and Faucet (25.65); the text's "Oven (86.00%)"
# falls in the 7th unseen column (WashingMachine in the released order): a discrepancy of the
# paper (or of the order) that we do not resolve. AVG is the paper's (category-averaged) value.
source: "RobMRAG paper, Table 1 (tab:results) and Table 2 (tab:ablation)"
table1:
  zero_shot:
    label: "Ours (Zero-shot)"
    backbone: "Qwen2-VL-7B-Instruct, no task training"
    categories: {Safe: 62.75, Door: 47.45, Display: 20.00, Refrigerator: 66.67, Laptop: 50.98,
      Lighter: 17.65, Microwave: 59.18, Mouse: 72.05, Box: 64.00, TrashCan: 43.14,
      KitchenPot: 49.02, Suitcase: 38.00, Pliers: 22.00, StorageFurniture: 67.85, Remote: 18.00,
      Bottle: 78.00, FoldingChair: 48.98, Toaster: 76.14, Lamp: 15.69, Dispenser: 67.47,
      Toilet: 60.78, Scissors: 25.49, Table: 82.75, Printer: 68.38, Kettle: 28.69, USB: 18.00,
      WashingMachine: 40.00, Oven: 64.71, Faucet: 13.73, Phone: 32.76}
    seen_avg: 49.25
    unseen_avg: 43.53
  all:
    label: "Ours (All)"
    backbone: "Qwen2-VL-7B-Instruct + LoRA"
    categories: {Safe: 66.67, Door: 51.56, Display: 22.00, Refrigerator: 82.27, Laptop: 96.08,
      Lighter: 18.73, Microwave: 82.27, Mouse: 87.12, Box: 66.00, TrashCan: 65.85,
      KitchenPot: 75.62, Suitcase: 56.32, Pliers: 32.00, StorageFurniture: 77.21, Remote: 22.00,
      Bottle: 96.00, FoldingChair: 72.92, Toaster: 83.51, Lamp: 20.84, Dispenser: 68.06,
      Toilet: 65.21, Scissors: 17.84, Table: 79.45, Printer: 78.21, Kettle: 56.09, USB: 42.00,
      WashingMachine: 86.00, Oven: 67.84, Faucet: 25.65, Phone: 57.13}
    seen_avg: 62.15
    unseen_avg: 57.54
  local:
    label: "Ours (Local)"
    backbone: "Qwen2-VL-7B-Instruct + LoRA, correct contacts only"
    categories: {Safe: 74.07, Door: 66.01, Display: 24.29, Refrigerator: 85.05, Laptop: 98.00,
      Lighter: 21.86, Microwave: 100.0, Mouse: 100.0, Box: 87.24, TrashCan: 72.12,
      KitchenPot: 88.24, Suitcase: 100.0, Pliers: 71.43, StorageFurniture: 82.12, Remote: 31.25,
      Bottle: 97.96, FoldingChair: 97.22, Toaster: 92.30, Lamp: 48.78, Dispenser: 71.14,
      Toilet: 72.22, Scissors: 20.31, Table: 83.33, Printer: 86.02, Kettle: 65.68, USB: 78.78,
      WashingMachine: 95.54, Oven: 78.15, Faucet: 28.57, Phone: 66.41}
    seen_avg: 75.45
    unseen_avg: 67.50
# Table 2 ("tab:ablation"): test seen / test unseen ASR.
table2:
  components:   # zero-shot, Qwen2-VL-7B-Instruct
    no_retrieval: {label: "w/o Retrieval (only vision input)", seen: 19.46, unseen: 19.01}
    text_cos: {label: "w/ Textual Retrieval + CosSim only", seen: 37.05, unseen: 34.62}
    text_imd: {label: "w/ Textual Retrieval + IMD only", seen: 45.55, unseen: 41.27}
    text_cos_imd: {label: "w/ Textual Retrieval + CosSim + IMD", seen: 47.34, unseen: 42.08}
    full: {label: "Full MRAG (w/ 3D Pose Align)", seen: 49.25, unseen: 43.53}
  backbones:    # fine-tuned, All setting
    - {label: "Qwen2-VL-7B-Instruct (base)", seen: 62.15, unseen: 57.54}
    - {label: "LLaMA3.2-11B-Vision-Instruct", seen: 62.93, unseen: 58.18}
    - {label: "Qwen2.5-VL-7B-Instruct", seen: 65.52, unseen: 60.63}
# The top-n / K figure ("fig:ablation"), test seen split, fine-tuned (All) setting: the paper
# states only the peaks ("peak success rate of 62.15% occurs at top-n=5, with larger values
# degrading performance by 0.61--1.48%"; "optimal K=6 achieves the best performance"), no curve.
sweeps:
  top_n: {best: 5, asr_at_best: 62.15, note: "larger top-n lose 0.61-1.48 points"}
  k: {best: 6, asr_at_best: 62.15, note: "best K; its ASR is the All-setting seen AVG (not stated separately)"}
