#!/usr/bin/env bash
# Every measurement still open on a GPU (issues 3, 6, 8), as one or two device calls: the lent machine
# goes back after 30 s idle and each call may run 10 min, so the parts are ordered by value and each
# writes its result under $OUT as soon as it is done (a part cut off by the time limit loses only
# itself). Usage on the device, from the repository root:
#
#     bash benchmarks/gpu_session.sh A     # issue 6: time-to-hover (gpu preset), then the thesis study (~9 min)
#     bash benchmarks/gpu_session.sh B     # issues 3, 8: QSF throughput, Monte-Carlo rate (~6 min)
#     bash benchmarks/gpu_session.sh C     # issues 3, 8 with the generated GPU kernels (nvcc, then Pallas):
#                                          # QSF kernel throughput, the 10k QSF_0 study; issue 6 time-to-hover (~9 min)
#     bash benchmarks/gpu_session.sh F     # session 13, issue 6: time-to-hover CLI variants, PPO probe, Q variants (~8 min)
#     bash benchmarks/gpu_session.sh E     # the rest: thesis-preset study, C-QSF MC rate, XLA QSF baseline,
#                                          # Pallas compile time against kernel length (~9 min)
#
# Part C's time limits can be cut for a short lease: T_QSF, T_MC, T_TTH, T_OPTS, T_TTH2, T_QSF2 (s), TTH_SEEDS; MC_CHUNK; STAGE_OPS: operations
# per Pallas kernel for the long programs (the QSF, the Monte-Carlo control period); MC_KERNEL: cuda or pallas.
# Needs only jax (preinstalled there) and this checkout (PYTHONPATH); no mujoco.
set -u
part=${1:-A}
OUT=${OUT:-/tmp/gpu_out}
# The device tool returns at most 8 files from $OUT, at most two folders down: everything is written under
# $W and packed into $OUT/results_$part.tgz after every part (a part cut off loses only itself).
W=${GPU_WORK:-/tmp/gpu_work_$part}
mkdir -p "$OUT" "$W"
export PYTHONPATH=$PWD XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total --format=csv > "$W/gpu_$part.txt" 2>&1
python -c "import jax; print(jax.__version__, jax.devices())" >> "$W/gpu_$part.txt" 2>&1
pack() { tar czf "/tmp/results_$part.tgz" -C "$W" . && mv "/tmp/results_$part.tgz" "$OUT/results_$part.tgz"; cp "$W/log_$part.txt" "$OUT/" 2>/dev/null; }
run() {  # name, timeout seconds, command...
  local name=$1 lim=$2; shift 2
  echo "== $name ($(date -u +%H:%M:%S))" | tee -a "$W/log_$part.txt"
  timeout "$lim" "$@" > "$W/$name.out" 2>&1
  last_rc=$?
  echo "   rc=$last_rc ($(date -u +%H:%M:%S))" | tee -a "$W/log_$part.txt"
  tail -n 25 "$W/$name.out"
  pack
}
if [ "$part" = A ]; then
  # issue 6: ppo_time_to_hover <= 5 s on one H100 (5 seeds cold + warm), gpu and fast presets
  run tth_gpu 300 env JAXAERO_STEPS_PRESETS="fast gpu" JAXAERO_TTH_PRESET=gpu JAXAERO_TTH_WARM_SEEDS=all \
      JAXAERO_TTH_LOGDIR="$W/tth_logs" python benchmarks/bench_ppo.py --only steps hover --out "$W/tth_gpu.txt"
  # issue 6: the thesis preset's reward study (r_a, r_b, r_c x 6 seeds, resumable from $OUT/thesis)
  run thesis 260 python -u -m jaxaero.thesis.ch6_study --out "$W/thesis" --parts thesis_rewards figures \
      --iterations 4000 --chunk 50 --train-wall-limit 170 --eval-at-limit
elif [ "$part" = C ]; then
  # issue 3: the full QSF's scalar program as a GPU kernel (goal >= 1e8 evals/s), with the XLA evaluation of
  # the same controller timed in the same process (side-by-side ratio). First the nvcc-built CUDA kernel
  # (XLA FFI; 3.2 s of nvcc for sm_90 on the development machine, where Triton took > 60 s on an H200)
  run qsf_cuda ${T_QSF:-120} env JAXAERO_BENCH_GPU_MODE=cuda python benchmarks/run.py bench_qsf_full_gpu
  # the cuda route first ran on a GPU in session 12 (H100: it worked); should it fail (an error, not the time limit,
  # rc 124, which a slow batch sweep can reach), the study takes the Pallas route
  if [ "$last_rc" != 0 ] && [ "$last_rc" != 124 ] && [ -z "${MC_KERNEL:-}" ]; then
    MC_KERNEL=pallas
    echo "   (qsf_cuda failed: mc10k_gpu uses pallas)" | tee -a "$W/log_$part.txt"
  fi
  # issue 8: the 10,000-scenario QSF_0 study at 1 kHz with every control period one GPU kernel (goal <= 60 s);
  # the same scenarios as docs/results/mc10k_1khz_scaled_c (rollout i from fold_in(PRNGKey(0), i))
  run mc10k_gpu ${T_MC:-150} env JAXAERO_GPU_KERNEL=${MC_KERNEL:-cuda} JAXAERO_GPU_STAGE_OPS=${STAGE_OPS:-1000} \
      python -m jaxaero.thesis.sls_studies mc --n 10000 --chunk ${MC_CHUNK:-5000} --integral scaled --kinds QSF_0 \
      --backend c-period --out "$W/mc10k_gpu"
  # issue 6: ppo_time_to_hover <= 5 s on one GPU (gpu preset, now with --async-host; 3 seeds cold, seed 0 warm)
  run tth_gpu ${T_TTH:-100} env JAXAERO_TTH_PRESET=gpu JAXAERO_TTH_WARM_SEEDS=0 JAXAERO_TTH_SEEDS=${TTH_SEEDS:-3} \
      JAXAERO_TTH_LOGDIR="$W/tth_logs" python benchmarks/bench_ppo.py --only hover --out "$W/tth_gpu.txt"
  # the training chunk's compile time under XLA:GPU options (GEMM autotuning, Triton GEMM fusions, LLVM level)
  run ppo_opts ${T_OPTS:-50} python benchmarks/ppo_compile_options.py
  # time-to-hover with `jaxaero train --compile-options fast`: no GEMM autotuning, no Triton GEMM fusions (64-wide
  # MLPs: compile time spent on nothing), the LLVM module split over the host's cores (jaxaero/rl/cli.py)
  run tth_gpu_noat ${T_TTH2:-70} env JAXAERO_TTH_ARGS="--compile-options fast" JAXAERO_TTH_PRESET=gpu \
      JAXAERO_TTH_WARM_SEEDS=0 JAXAERO_TTH_SEEDS=2 JAXAERO_TTH_LOGDIR="$W/tth_logs_noat" \
      python benchmarks/bench_ppo.py --only hover --out "$W/tth_gpu_noat.txt"
  # the Pallas route, the QSF as Pallas kernels of STAGE_OPS operations (session 6: one 2,000-op kernel
  # compiled in 23 s, 8,000 ops not in ~100 s; gpu_kernel_scaling.py in part E measures the curve)
  run qsf_gpu ${T_QSF2:-40} env JAXAERO_BENCH_GPU_MODE=pallas JAXAERO_GPU_STAGE_OPS=${STAGE_OPS:-1000} \
      python benchmarks/run.py bench_qsf_full_gpu
elif [ "$part" = F ]; then
  # session 13, issue 6 (cold time-to-hover <= 5 s): the CLI variants side by side on one machine (base = the
  # committed d8c6011 CLI in _base/, carried), then where the compile and the iteration time go, then the Q variants
  for v in ${TTH_VARIANTS:-base order split graphs split_graphs flat split_graphs_flat}; do
    case $v in
      base) dir=_base; args="--compile-options fast" ;;
      order) dir=.; args="--compile-options fast" ;;
      graphs) dir=.; args="--compile-options graphs" ;;
      split_graphs) dir=.; args="--compile-options graphs --program split" ;;
      flat) dir=.; args="--compile-options fast --optimizer flat" ;;
      graphs_flat) dir=.; args="--compile-options graphs --optimizer flat" ;;
      split_graphs_flat) dir=.; args="--compile-options graphs --program split --optimizer flat" ;;
      *) dir=.; args="--compile-options fast --program $v" ;;
    esac
    run tth_$v ${T_TTH:-60} env -C "$dir" PYTHONPATH="$PWD/$dir" JAXAERO_TTH_ARGS="$args ${TTH_EXTRA:-}" \
        JAXAERO_TTH_PRESET=gpu JAXAERO_TTH_WARM_SEEDS= JAXAERO_TTH_SEEDS=${TTH_SEEDS:-3} \
        JAXAERO_TTH_LOGDIR="$W/tth_logs_$v" python "$PWD/benchmarks/bench_ppo.py" --only hover --out "$W/tth_$v.txt"
  done
  # (after the time-to-hover runs, which are what the issue needs: a short lease loses only the diagnostics)
  run probe ${T_PROBE:-170} python benchmarks/ppo_gpu_probe.py ${PROBE:-} --timeout 45 --out "$W/probe.txt"
  run tune ${T_TUNE:-200} env SEEDS="0 1 2 3 4 5" MAXIT=500 EVERY=10 python -u benchmarks/tune_gpu_preset.py \
      ${TUNE:-Q_128x8_joint8 Q_lr1e-3 Q_lr7e-4 Q_clip0.3 Q_sigma-2 Q_mb2_lr1e-3 Q_256x8_lr1e-3 Q_gamma0.97} \
      --out "$W/tune.jsonl"
elif [ "$part" = E ]; then
  # what C leaves: the thesis-preset reward study (issue 6), the C-QSF Monte-Carlo rate, the XLA QSF baseline
  run thesis 260 python -u -m jaxaero.thesis.ch6_study --out "$W/thesis" --parts thesis_rewards figures \
      --iterations 4000 --chunk 50 --train-wall-limit 170 --eval-at-limit
  run rate_c 90 python -m jaxaero.thesis.sls_studies rate --kind QSF_0 --n 5000 --t-final 20 --integral scaled --backend c
  run qsf_xla 110 python benchmarks/run.py bench_qsf_full
  run scaling 60 python benchmarks/gpu_kernel_scaling.py 12 25
else
  # issue 3: qsf_full_eval_throughput on the GPU (goal >= 1e8 evals/s; batches up to 2^20)
  run qsf 240 python benchmarks/run.py bench_qsf_full
  # issue 8: mc_sls_rollouts_per_s, 20 s QSF_0 closed loops at 1 kHz (goal 10,000 in <= 60 s), float64 and float32
  run mc_rate_f64 150 python -m jaxaero.thesis.sls_studies rate --kind QSF_0 --n 2048 --t-final 20 --integral scaled
  run mc_rate_f32 150 python -m jaxaero.thesis.sls_studies rate --kind QSF_0 --n 4096 --t-final 20 --integral scaled --f32
fi
ls -la "$W" >> "$W/log_$part.txt"; pack
