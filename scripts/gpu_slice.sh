# The paper-profile slice on one GPU machine, in three device calls to one warm machine (what it
# needs is larger than one call may carry, and longer than one call may run). Run from the
# repository root there as `bash scripts/gpu_slice.sh CALL` with CALL 1, 2 or 3. Each call packs
# its JSON and logs into one $OUT/callCALL.tar.gz (a call brings back at most 8 files); the
# slice's data stays in .slice/ (ignored), which the warm machine keeps for the next call.
#   1: carry .gl .devwheels/a: with LORA=1 (carry .devwheels/p too) call 3's LoRA run first;
#      `robmrag bench sim` on 16 workers (BENCH_N=0: not); the paper profile's assets and test
#      set (or, where .slice/testset/episodes.jsonl and trials.jsonl are carried, a test set
#      built beforehand on another machine, only the assets), then the KB's simulated trials
#      (the kb stage stops at its features, whose encoders come in call 2; every finished
#      trial is in its log)
#   2: carry .devwheels/b .devwheels/e: the kb stage resumes its trial log and computes the
#      features, then the zero-shot evaluation of the paper-scale test set (rows written as they
#      come; CALL2_STAGES=kb: not); with PRETRAIN=1 then call 3's pretraining (ALL_STEPS
#      steps, one seed), so that call 3 runs ALL_STAGES=finetune,evaluate_all; with LORA=1
#      (carry .devwheels/p too) then call 3's LoRA run
#   3: carry .devwheels/p: the evaluation resumes whatever call 2 left (RESUME_SECONDS=0: not);
#      with ALL=1 (where call 2 has not run: ALL_STAGES=kb,pretrain,finetune,evaluate_all, and
#      carry .devwheels/b .devwheels/e too, after a call 1 whose KB_SECONDS let every trial
#      finish) a short pretraining and fine-tuning of one seed (ALL_STEPS steps each; the
#      no-reference adapter, 3,000 steps in the profile, only with ALL_NOREF_STEPS > 0) and the
#      All setting's evaluation with the embedded MLLM through the service (on an H100 2.74
#      episodes/s with generator.batch_size 1: about 13 min for 2,100, more than one call; rows
#      resume, so a later call 3 with ALL_STAGES=evaluate_all goes on with the same adapter,
#      where pretrain / finetune would train afresh); then (LORA=0: not) LoRA at Qwen2-VL's 2B
#      and 7B sizes (scripts/lora_scale.py) and, with SCALING_N > 0,
#      `robmrag bench scaling` on 1..16 workers. With ALL=1 GEN_BENCH=1, before the All stages,
#      scripts/bench_service_generate.py times the served generation of an untrained model of
#      the profile's size for 16 workers at 1, 2 and 4 service copies, then the same part in
#      process at each batch size they reached (about 2.5 minutes);
#      ALL_REPLICAS=N runs the All stages with serve.replicas N instead of the slice's, and
#      ALL_REPLICAS=best with the count that bench found fastest, in this call or an earlier
#      one on the same machine (a serving setting: the rows are the same at any count,
#      tests/sim/test_kb_build.py, and resume across counts); ALL_PART_REPLICAS='{generate: 1}'
#      holds the MLLM apart (serve.part_replicas)
#   ab: AB_OLD=DIR (carry DIR): call 2's evaluation once more with another commit's code
#   allb: after ALL=1's All stages, the All evaluation once more from a cold data folder of its
#      own (.slice_b: the same assets, KB, test set and trained weights; no rows, no reference
#      cache) with ALLB_PART_REPLICAS as serve.part_replicas (default {generate: 1}: one MLLM
#      for every worker, the encoders and the refinement in serve.replicas copies), for ALLB_SECONDS:
#      a throughput pair on one warm machine (the same ALL_STEPS / ALL_VALIDATION as the All
#      stages; the rows are the same for any split)
# Overrides of profiles/paper.yaml: the KB's simulated records per category (KB_PER_CATEGORY,
# default 300 of the profile's 1000; on an H100 its 16,178 trials took about 750 s and its
# features 134 s, which with the zero-shot evaluation fills most of a 30-minute device budget,
# so a slice that also runs the All setting wants KB_PER_CATEGORY=100), the test episodes per
# category (TESTSET_PER_CATEGORY, default the profile's 70)
# and the text encoder: WordLlama (19 MB, in .devwheels/b with its own dependencies toml, pydantic,
# pydantic-core, annotated-types and typing-inspection, which the GPU image lacks) instead of
# MiniLM, whose 88 MB weights cannot travel in one call beside SAPIEN; and where RobMRAG's neural
# parts run (SERVE_MODE, default service: one inference service holding the GPU for all workers)
# and in how many copies (SERVE_REPLICAS, default 4: each copy does its share of the service's CPU
# work, the preprocessing and the refinement's reconstruction and matching, beside the others).
# The paper profile's kb stage once failed its twin check by shape parameters
# (reports/metrics/paper_kb_twin_check_cpu.json, the distance of the time); before a GPU run,
# check the twin rule on the assets in seconds with scripts/family_distances.py (README).
# The slice's settings (SLICE_SETTINGS) that call 1 was given are kept in .slice/slice.env, and
# calls 2 and 3 take them from there unless they set them themselves: a later call that forgot
# KB_PER_CATEGORY once resumed the KB towards the default 300 instead of call 1's 100.
set -u
call=${1:?usage: bash scripts/gpu_slice.sh 1|2|3|ab}
SLICE_SETTINGS=(KB_PER_CATEGORY TESTSET_PER_CATEGORY SERVE_MODE SERVE_REPLICAS)
mkdir -p .slice
if [ "$call" = 1 ]; then
  : > .slice/slice.env
  for v in "${SLICE_SETTINGS[@]}"; do
    [ -n "${!v:-}" ] && printf '%s=%s\n' "$v" "${!v}" >> .slice/slice.env
  done
elif [ -f .slice/slice.env ]; then
  while IFS='=' read -r k v; do
    [ -n "$k" ] && [ -z "${!k:-}" ] && export "$k=$v"
  done < .slice/slice.env
fi
for v in "${SLICE_SETTINGS[@]}"; do echo "slice setting $v=${!v:-(default)}"; done
. scripts/gpu_env.sh
export TORCH_EXTENSIONS_DIR="$PWD/.devsite/torch_extensions"
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
OVR=(base.data_dir=.slice base.reports_dir=.slice/reports "kb.sim_records_per_category=${KB_PER_CATEGORY:-300}"
     "testset.episodes_per_category=${TESTSET_PER_CATEGORY:-70}"
     "encoders.text={name: wordllama, device: cpu}" "serve.mode=${SERVE_MODE:-service}"
     "serve.replicas=${SERVE_REPLICAS:-4}")
slice() { timeout "$1" python3 scripts/paper_slice.py ".slice/call$call.json" "$2" "${OVR[@]}" \
  "${@:3}" 2>&1 | tee -a "$OUT/slice_call$call.log"; }
# the All setting's short training of one seed (a throughput run, not the profile's training),
# the same overrides wherever its stages run (calls 2 and 3); ALL_VALIDATION=0 holds out no
# train instance, so the fine-tuning skips its validation episodes (about 75 s on an H200)
TRAIN_OVR=("base.train_seeds=[0]" "pretrain.steps=${ALL_STEPS:-300}"
           "finetune.steps=${ALL_STEPS:-300}" "finetune.no_reference_steps=${ALL_NOREF_STEPS:-0}"
           "pretrain.validation_instances_per_category=${ALL_VALIDATION:-1}")
# gsplat's CUDA extension compiles (about 90 s; once per machine) beside what a call runs first;
# the evaluation's workers wait for it
gsplat_compile() { (python3 -c "from robmrag.refine.render import compare_backends as c; \
  print(c(2000, 64, 64))" > "$OUT/gsplat_compile.log" 2>&1 &); }
# its JSON stays in .slice/ too, for a later call's ALL_REPLICAS=best (each call empties $OUT)
gen_bench() { timeout "${GEN_BENCH_SECONDS:-180}" python3 scripts/bench_service_generate.py \
  .slice/bench_service_generate_gpu.json --untrained-size m --params profiles/paper.yaml \
  --device cuda --workers 16 --requests "${GEN_BENCH_REQUESTS:-6}" --replicas 1 2 4 \
  --inprocess-repeats 3 2>&1 \
  | tee "$OUT/bench_service_generate.log"; cp .slice/bench_service_generate_gpu.json "$OUT/" 2>/dev/null; }
# the replica count of that bench's highest answers/s (the slice's own where it did not finish)
best_replicas() { python3 -c "import json, sys; r = json.load(open(sys.argv[1]))['replicas']; \
  print(max(r, key=lambda k: r[k]['answers_per_s']))" .slice/bench_service_generate_gpu.json \
  2>/dev/null || echo "${SERVE_REPLICAS:-4}"; }
lora() { timeout "$1" python3 scripts/lora_scale.py "$OUT/lora_scale_gpu.json" --sizes 2b,7b \
  --steps 10 --batch 4 --gen-batch 16 --adapters /tmp/adapters 2>&1 | tee "$OUT/lora_scale.log"; }
case $call in
  1)
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
    # LORA=1 (carry .devwheels/p too): LoRA at 2B / 7B size first, instead of in call 3
    [ "${LORA:-0}" = 1 ] && lora "${LORA_SECONDS:-240}"
    [ "${BENCH_N:-2}" -gt 0 ] && timeout 120 python3 -m robmrag.cli bench sim --workers 16 \
      --n "${BENCH_N:-2}" --fresh 2 2>&1 | tee "$OUT/bench_sim.log"
    # a test set built elsewhere and carried (.slice/testset/{episodes,trials}.jsonl: the
    # evaluations read only those) is used as it is; the assets are rebuilt (deterministic)
    if [ -f .slice/testset/episodes.jsonl ]; then slice 120 assets; else slice 200 assets,testset; fi
    slice "${KB_SECONDS:-270}" kb
    ;;
  2)
    gsplat_compile
    # CALL2_STAGES=kb: the KB alone (the zero-shot evaluation left for a later call 3)
    slice "${EVAL_SECONDS:-520}" "${CALL2_STAGES:-kb,evaluate}"
    cp -r .slice/evaluate "$OUT/evaluate" 2>/dev/null
    [ "${PRETRAIN:-0}" = 1 ] && slice "${PRETRAIN_SECONDS:-150}" pretrain "${TRAIN_OVR[@]}"
    [ "${LORA:-0}" = 1 ] && lora "${LORA_SECONDS:-240}"
    ;;
  3)
    # RESUME_SECONDS=0: not (call 2's evaluation finished)
    [ "${RESUME_SECONDS:-200}" -gt 0 ] && slice "${RESUME_SECONDS:-200}" evaluate
    # ALL=1: the All setting with the embedded MLLM through the service, after a short
    # pretraining and fine-tuning of one seed (ALL_STEPS each: a throughput run, not the
    # profile's training); every row is in .slice/evaluate/all as it comes
    if [ "${ALL:-0}" = 1 ]; then
      gsplat_compile
      [ "${GEN_BENCH:-0}" = 1 ] && gen_bench
      all_ovr=()
      if [ -n "${ALL_REPLICAS:-}" ]; then
        r=$ALL_REPLICAS; [ "$r" = best ] && r=$(best_replicas)
        echo "All stages with serve.replicas=$r" | tee -a "$OUT/slice_call$call.log"
        all_ovr=("serve.replicas=$r")
      fi
      # ALL_PART_REPLICAS='{generate: 1}': the MLLM apart (serve.part_replicas; rows resume
      # across splits, as across counts)
      [ -n "${ALL_PART_REPLICAS:-}" ] && all_ovr+=("serve.part_replicas=$ALL_PART_REPLICAS")
      slice "${ALL_SECONDS:-400}" "${ALL_STAGES:-pretrain,finetune,evaluate_all}" "${TRAIN_OVR[@]}" \
        "${all_ovr[@]}"
    fi
    cp -r .slice/evaluate "$OUT/evaluate" 2>/dev/null
    [ "${LORA:-1}" = 1 ] && lora 300
    [ "${SCALING_N:-0}" -gt 0 ] && timeout 240 python3 -m robmrag.cli bench scaling \
      --n "$SCALING_N" --workers-list 1 2 4 8 16 --figure "$OUT/sim_scaling_gpu.png" \
      --metrics "$OUT/bench_scaling_gpu.json" 2>&1 | tee "$OUT/bench_scaling.log"
    ;;
  allb)
    mkdir -p .slice_b
    for d in assets pretrain finetune; do ln -sfn "$PWD/.slice/$d" ".slice_b/$d"; done
    timeout "${ALLB_SECONDS:-240}" python3 scripts/paper_slice.py .slice/callallb.json \
      evaluate_all "${OVR[@]}" "${TRAIN_OVR[@]}" base.data_dir=.slice_b \
      base.reports_dir=.slice_b/reports kb.dir=.slice/kb testset.dir=.slice/testset \
      "serve.part_replicas=${ALLB_PART_REPLICAS:-{generate: 1\}}" 2>&1 | tee -a "$OUT/slice_callallb.log"
    cp -r .slice_b/evaluate "$OUT/evaluate_b" 2>/dev/null
    ;;
  ab)
    # AB_OLD=DIR (carry it): the zero-shot evaluation again with another commit's robmrag and
    # scripts, unpacked in DIR (`git archive COMMIT robmrag scripts | tar x -C DIR`), on the same
    # KB, test set and settings, from a cold data folder of its own (.slice_ab: no reference
    # cache, as the first evaluation had none), for a before / after pair on one warm machine
    mkdir -p .slice_ab && ln -sfn "$PWD/.slice/assets" .slice_ab/assets
    old=$(realpath "${AB_OLD:?AB_OLD=DIR}")
    PYTHONPATH="$old:$PYTHONPATH" python3 -c "import robmrag; print('ab: robmrag from', \
      robmrag.__file__)" 2>&1 | tee -a "$OUT/slice_callab.log"
    PYTHONPATH="$old:$PYTHONPATH" timeout "${EVAL_SECONDS:-520}" python3 \
      "$old/scripts/paper_slice.py" .slice/callab.json evaluate "${OVR[@]}" \
      base.data_dir=.slice_ab base.reports_dir=.slice_ab/reports kb.dir=.slice/kb \
      testset.dir=.slice/testset 2>&1 | tee -a "$OUT/slice_callab.log"
    ;;
esac
cp .slice/call*.json "$OUT/" 2>/dev/null
mkdir -p "$OUT/metrics"; cp .slice/reports/metrics/{testset,kb,evaluate_zero_shot}.json "$OUT/metrics/" 2>/dev/null
du -sh .slice/* 2>/dev/null | tee "$OUT/slice_sizes.txt"
tar czf "/tmp/call$call.tar.gz" -C "$OUT" . && rm -rf "${OUT:?}"/* && mv "/tmp/call$call.tar.gz" "$OUT/"
true
