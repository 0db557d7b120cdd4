#!/usr/bin/env bash
# Issue 17 on the 2-core CPU machine: data, feature caches, the new embedded model, the ablation
# arms and the generalisation table. Run from the repository root; each step says where it writes.
# Times are for the 2-core development machine (no native bf16: float32).
set -euo pipefail
SEEN_V1="synth_mug synth_chair synth_car synth_lamp synth_vase synth_bottle synth_lshape synth_teddy synth_toyplane synth_house"

# 1. data (version 2.0 procedural preset; and a version 1.0 set of the same frame count per
#    sequence for the data ablation)
quacamfm synth data/synth_proc --preset proc --seed 0 --workers 2
quacamfm synth data/synth_v1 --preset small --num-frames 24 --categories $SEEN_V1 --seed 0

# 2. the new embedded model (cpu_v2 preset: context encoder over 2 x 2 patch tokens, 6000 steps);
#    its first run builds the feature cache of the procedural train split
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --data data/synth_proc --out runs/v2_main \
  --set feature_cache_dir=data/feature_cache_proc

# 3. ablation arms and the paper's comparison on the new data: same budget for every arm
#    (2000 steps of at most 64 images), one thread each
ARM="--steps 2000 --set data.images_per_batch=64"
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --data data/synth_proc --out runs/abl_context \
  $ARM --set feature_cache_dir=data/feature_cache_proc
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --data data/synth_proc --out runs/abl_frame \
  $ARM --set feature_cache_dir=data/feature_cache_proc --set model.tokens=frame \
  --set model.patch_pool=0
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --data data/synth_v1 --out runs/abl_v1data \
  $ARM --set feature_cache_dir=data/feature_cache_v1
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --data data/synth_proc --out runs/abl_lerp \
  $ARM --set feature_cache_dir=data/feature_cache_proc --rotation-path lerp
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --data data/synth_proc --out runs/abl_posereg \
  $ARM --set feature_cache_dir=data/feature_cache_proc --method posereg
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --data data/synth_proc --out runs/abl_diffusion \
  $ARM --set feature_cache_dir=data/feature_cache_proc --method diffusion

# 4. the table (in-distribution, held-out style, RE10K-format walk-throughs, the version 1.0
#    renderer, real apple and fox photos: 5 random subsets of 10)
PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_main \
  --method New=quacamfm:runs/v2_main --method Old=quacamfm:src/quacamfm/assets/quacamfm_cpu.pt
