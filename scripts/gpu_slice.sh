# The paper-profile slice on one GPU machine, in three device calls to one warm machine (the
# files it needs are larger than one call may carry; scripts/gpu_env.sh joins them). Run from the
# repository root there as `bash scripts/gpu_slice.sh CALL` with CALL 1, 2 or 3; each call writes
# its JSON and logs to $OUT, and the slice's data stays in .slice/ (ignored) for the next call.
#   1: carry .gl .devwheels/a .devwheels/m1: `robmrag bench sim` with 16 workers, the paper
#      profile's assets and test set, `robmrag bench scaling` on 1..16 workers
#   2: carry .devwheels/m2: the KB's simulated trials (the stage stops at its features, whose
#      encoder weights come in call 3), with gsplat's CUDA extension compiled beside it
#   3: carry .devwheels/m3: the KB resumes (every trial is in its log) and computes its
#      features, then the zero-shot evaluation of the paper-scale test set
set -u
call=${1:?usage: bash scripts/gpu_slice.sh 1|2|3}
. scripts/gpu_env.sh
export TORCH_EXTENSIONS_DIR="$PWD/.devsite/torch_extensions"
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT" .slice
KB="kb.sim_records_per_category=${KB_PER_CATEGORY:-500}"
slice() { timeout "$1" python3 scripts/paper_slice.py ".slice/call$call.json" "$2" \
  base.data_dir=.slice "$KB" 2>&1 | tee -a "$OUT/slice_call$call.log"; }
case $call in
  1)
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
    timeout 150 python3 -m robmrag.cli bench sim --workers 16 --n 4 --fresh 2 2>&1 \
      | tee "$OUT/bench_sim.log"
    slice 300 assets,testset
    timeout 150 python3 -m robmrag.cli bench scaling --n 4 --workers-list 1 2 4 8 16 \
      --figure "$OUT/sim_scaling_gpu.png" --metrics "$OUT/bench_scaling_gpu.json" 2>&1 \
      | tee "$OUT/bench_scaling.log"
    ;;
  2)
    (python3 -c "from robmrag.refine.render import compare_backends as c; print(c(2000, 64, 64))" \
      > "$OUT/gsplat_compile.log" 2>&1 &)
    slice 520 kb
    ;;
  3)
    slice 560 kb,evaluate
    cp -r .slice/evaluate "$OUT/evaluate" 2>/dev/null
    ;;
esac
cp .slice/call*.json "$OUT/" 2>/dev/null
mkdir -p "$OUT/metrics"; cp reports/metrics/{testset,kb,evaluate_zero_shot}.json "$OUT/metrics/" 2>/dev/null
du -sh .slice/* 2>/dev/null | tee "$OUT/slice_sizes.txt"
true
