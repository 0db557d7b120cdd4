#!/usr/bin/env bash
# Reproduces the CPU figures of the README (2 cores, no GPU). Run from the repository root.
# Each step prints where it writes; times are for the 2-core development machine.
set -euo pipefail
DATA=${DATA:-data/synth_default}
CACHE=${CACHE:-data/feature_cache_cpu}
RUNS=${RUNS:-runs}
OUT=${OUT:-out}

# 1. the default synthetic CO3D-format dataset (2000 sequences x 50 frames)
[ -d "$DATA" ] || quacamfm synth "$DATA" --preset default --seed 0 --workers 2

# 2. train QuacamFM, QuacamFM-lerp and the two learned baselines with the same preset and budget
#    (frozen EfficientNet-Lite0, features cached once and shared; bf16 autocast, 25,000 steps
#    of at most 128 images each). QuacamFM ran alone with both cores (26 min); the other three
#    side by side with one thread each (the thread count changes the wall time, not the recipe).
train() {  # threads, name, extra args
  OMP_NUM_THREADS=$1 quacamfm train --preset cpu --data "$DATA" --out "$RUNS/$2" \
    --set feature_cache_dir="$CACHE" "${@:3}"
}
train 1 cpu_slerp --steps 1 --set ckpt_every=1000000 >/dev/null  # builds the shared feature cache
rm -rf "$RUNS/cpu_slerp"
train 2 cpu_slerp
train 1 cpu_lerp --rotation-path lerp &
train 1 cpu_posereg --method posereg &
train 1 cpu_diffusion --method diffusion & wait

# 3. the comparison tables at 10 frames and the accuracy-vs-N plots (same items and seeds)
M=(--method "QuacamFM=quacamfm:$RUNS/cpu_slerp" --method "QuacamFM-lerp=quacamfm:$RUNS/cpu_lerp"
   --method "PoseReg=posereg:$RUNS/cpu_posereg" --method "Diffusion=diffusion:$RUNS/cpu_diffusion"
   --method random --method oracle)
quacamfm eval "${M[@]}" --data "synthetic:$DATA:seen" --frames 10 --out "$OUT/eval_seen_n10"
quacamfm eval "${M[@]}" --data "synthetic:$DATA:unseen" --frames 10 --out "$OUT/eval_unseen_n10"
quacamfm eval "${M[@]}" --data "synthetic:$DATA:seen" --frames 3,5,8,10,15,20 --max-sequences 3 \
  --out "$OUT/eval_seen_sweep"
# consensus of 8 hypotheses of the stochastic methods (the medoid row: diagnostics/consensus_variants.py)
C=(--method "QuacamFM-consensus8=consensus:quacamfm:$RUNS/cpu_slerp"
   --method "QuacamFM-lerp-consensus8=consensus:quacamfm:$RUNS/cpu_lerp"
   --method "Diffusion-consensus8=consensus:diffusion:$RUNS/cpu_diffusion")
for split in seen unseen; do
  quacamfm eval "${C[@]}" --data "synthetic:$DATA:$split" --frames 10 --hypotheses 8 \
    --out "$OUT/eval_${split}_n10_consensus8"
done

# guided flow on a 20-sequence subset, and the uncertainty study
quacamfm eval --method "QuacamFM-guided=quacamfm-guided:$RUNS/cpu_slerp" \
  --method "QuacamFM=quacamfm:$RUNS/cpu_slerp" --data "synthetic:$DATA:seen" --frames 10 \
  --max-sequences 2 --out "$OUT/seen_n10_guided"
quacamfm spread --method "quacamfm:$RUNS/cpu_slerp" \
  --data "synthetic:$DATA:all" --frames 10 --hypotheses 8 --max-sequences 4 --json "$OUT/uncertainty.json"

# 4. speed: inference, and training throughput (cpu preset as it stands / float32 / float32 with
#    the for-loop AdamW, interleaved rounds; paper preset; 1- vs 2-process DDP)
OMP_NUM_THREADS=2 python benchmarks/train_throughput.py --steps 20 --b 6 --n 10 --rounds 5
quacamfm bench --method "QuacamFM=quacamfm:$RUNS/cpu_slerp" --method "QuacamFM-lerp=quacamfm:$RUNS/cpu_lerp" \
  --method "PoseReg=posereg:$RUNS/cpu_posereg" --method "Diffusion=diffusion:$RUNS/cpu_diffusion" \
  --frames 5,10,20 --steps 30 --repeats 5 --out "$OUT/bench"
