# One device call (carry .devwheels/p .devwheels/e): LoRA of Qwen2-VL at its 2B and 7B sizes
# (scripts/lora_scale.py: s/sample, tokens/s, peak memory, batched answers/s, the peft adapter) and
# the inference service against 16 in-worker encoder copies on the GPU (scripts/bench_service.py:
# batch sizes and per-part medians). What needs no simulator and no KB, for when a session gets one
# call of a GPU and not the three of scripts/gpu_slice.sh. Run from the repository root there:
#   bash scripts/gpu_lora_service.sh
# Results in $OUT: gpu.txt, lora_scale_gpu.json, bench_service_gpu.json and their logs.
set -u
. scripts/gpu_env.sh
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
timeout "${LORA_SECONDS:-300}" python3 scripts/lora_scale.py "$OUT/lora_scale_gpu.json" \
  --sizes 2b,7b --steps 10 --batch 4 --gen-batch 16 --adapters /tmp/adapters \
  > "$OUT/lora_scale.log" 2>&1
tail -25 "$OUT/lora_scale.log"
# SERVICE_SECONDS=0: LoRA only (a session with little device time left)
if [ "${SERVICE_SECONDS:-200}" -gt 0 ]; then
  timeout "${SERVICE_SECONDS:-200}" python3 scripts/bench_service.py "$OUT/bench_service_gpu.json" \
    --params profiles/paper.yaml --workers 16 --queries 24 --max-batch 16 \
    > "$OUT/bench_service.log" 2>&1
  tail -15 "$OUT/bench_service.log"
fi
