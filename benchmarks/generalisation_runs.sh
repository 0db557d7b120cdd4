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

# 3. ablation arms on the new data, same budget for every arm (2000 steps of at most 64 images,
#    one thread each)
ARM="--steps 2000 --set data.images_per_batch=64"
P="--data data/synth_proc --set feature_cache_dir=data/feature_cache_proc"
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/abl_v1data $ARM \
  --data data/synth_v1 --set feature_cache_dir=data/feature_cache_v1
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/abl_frame $ARM $P \
  --set model.tokens=frame --set model.patch_pool=0
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/abl_context $ARM $P
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/abl_lerp $ARM $P --rotation-path lerp
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/abl_posereg $ARM $P --method posereg
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/abl_diffusion $ARM $P --method diffusion
# partial fine-tuning of the backbone: abl_context with blocks[4] (the top block up to the block4
# map) trainable at 0.1 x lr, no feature cache (the cache gives the standardisation statistics of
# the initial backbone). Its step cost against the cached arm first (medians, one thread, on the
# 2-core machine shared with another job, docs/generalisation/finetune.md: k = 1 9.2x to 9.5x
# the cached step channels-last, as now, 15.3x in the default format; k = 2 10.2x); at the load
# then 2000 steps projected to about 100 min, beyond the session: 1700 steps (cosine over 1700;
# trained in 73.6 min), plus the cached arm at the same 1700 steps as its control
OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/finetune_step_cost.py --data data/synth_proc \
  --cache data/feature_cache_proc --ks 0,1,2
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/abl_finetune --steps 1700 \
  --set data.images_per_batch=64 $P --set cache_features=false \
  --set model.backbone_trainable_blocks=1
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/abl_context1700 --steps 1700 \
  --set data.images_per_batch=64 $P

# 4. the table: in-distribution (25 test sequences per capture type), held-out style (100),
#    RE10K-format walk-throughs (60), the version 1.0 renderer (52), real apple and fox photos
#    (5 random subsets of 10); one folder per method, merged by `report`
ev() {
  PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_abl/$1 --method "$1=$2" \
    --sets proc,v1 --max-sequences 25
  PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_abl/$1 --method "$1=$2" \
    --sets heldout,re10k,apple,fox --max-sequences 100
}
ev Random random
ev Old quacamfm:src/quacamfm/assets/quacamfm_cpu.pt
ev New quacamfm:runs/v2_main
ev V1data quacamfm:runs/abl_v1data
ev Frame quacamfm:runs/abl_frame
ev Context quacamfm:runs/abl_context
ev Lerp quacamfm-lerp:runs/abl_lerp
ev PoseReg posereg:runs/abl_posereg
ev Diffusion diffusion:runs/abl_diffusion
OMP_NUM_THREADS=1 ev Finetune quacamfm:runs/abl_finetune
OMP_NUM_THREADS=1 ev Context1700 quacamfm:runs/abl_context1700
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_abl/* --out docs/generalisation

# 5. steps and solver of the new model (held-out style, and 25 in-distribution sequences per type)
for D in "unseen:heldout:" "seen:seen:--max-sequences 25"; do
  IFS=: read -r SPLIT NAME MAX <<< "$D"
  quacamfm eval --method New=quacamfm:runs/v2_main --data synthetic:data/synth_proc:$SPLIT \
    --frames 10 $MAX --sweep steps=10,20,30,50,80 --protocol posediffusion --out out/sweep_steps_$NAME
  quacamfm eval --method New=quacamfm:runs/v2_main --data synthetic:data/synth_proc:$SPLIT \
    --frames 10 $MAX --steps 10 --sweep solver=euler,heun --protocol posediffusion \
    --out out/sweep_solver10_$NAME
done

# 6. the embedded model's training budget spent (at most 90 min; docs/generalisation/budget.md):
#    the frame trunk and the context trunk, same data and cache, one thread each, side by side.
#    Step counts from the step cost (frame 2.4x cheaper): 16000 steps (77.1 min) and 7500 (71.8 min).
#    The first is the preset cpu_proc (same resolved config; a test checks it against
#    docs/generalisation/v2_frame_config.json)
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/v2_frame $P --steps 16000 \
  --set model.tokens=frame --set model.patch_pool=0 &
OMP_NUM_THREADS=1 quacamfm train --preset cpu_v2 --out runs/v2_ctx $P --steps 7500 &
wait
OMP_NUM_THREADS=1 ev Frame16k quacamfm:runs/v2_frame
OMP_NUM_THREADS=1 ev Ctx7500 quacamfm:runs/v2_ctx
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_abl/{Context,Diffusion,Frame,Lerp,New,Old,PoseReg,Random,V1data,Finetune,Context1700,Frame16k,Ctx7500} \
  --out docs/generalisation
# item by item (benchmarks/generalisation_paired.py): model A against each model B, into
# docs/generalisation/paired_a_b.md (labels lower-cased)
paired() {
  local a=$1 b
  shift
  for b in "$@"; do
    python benchmarks/generalisation_paired.py out/gen_abl/$a out/gen_abl/$b \
      --out "docs/generalisation/paired_${a,,}_${b,,}.md"
  done
}
paired Frame16k Old Ctx7500
# memorisation: 200 training sequences from the cached features, against the test split above
for R in v2_main v2_ctx v2_frame; do
  OMP_NUM_THREADS=1 QUACAMFM_DATA=data/synth_proc PYTHONPATH=src \
    python benchmarks/diagnostics/train_eval.py runs/$R data/feature_cache_proc
done
# steps and solver of Frame16k (as in 5.)
for D in "unseen:heldout:" "seen:seen:--max-sequences 25"; do
  IFS=: read -r SPLIT NAME MAX <<< "$D"
  quacamfm eval --method Frame16k=quacamfm:runs/v2_frame --data synthetic:data/synth_proc:$SPLIT \
    --frames 10 $MAX --sweep steps=10,20,30,50,80 --protocol posediffusion --no-plots \
    --out out/sweep_frame_steps_$NAME
  quacamfm eval --method Frame16k=quacamfm:runs/v2_frame --data synthetic:data/synth_proc:$SPLIT \
    --frames 10 $MAX --steps 10 --sweep solver=euler,heun --protocol posediffusion --no-plots \
    --out out/sweep_frame_solver10_$NAME
done
# 7. the data lever against memorisation (docs/generalisation/deform.md): generator version 2.1
#    (preset proc_deform: random affine deformations of the training objects, 12 frames,
#    2,270 training-style sequences; seed 1, so no scene of it is a version 2.0 test scene)
#    and the Frame16k recipe (preset cpu_proc) on it, alone on the machine with two threads
quacamfm synth data/synth_deform --preset proc_deform --seed 1 --workers 2
# the Frame16k recipe on the version 2.1 data (its sequences have 12 frames); sections 9, 10 too
D21="--preset cpu_proc --data data/synth_deform --set feature_cache_dir=data/feature_cache_deform \
  --set data.n_range=[3,12]"
OMP_NUM_THREADS=2 quacamfm train $D21 --out runs/v21_frame
OMP_NUM_THREADS=1 ev Deform16k quacamfm:runs/v21_frame
# the merged table of the models in GEN (each later section adds its own)
GEN="Context Diffusion Frame Lerp New Old PoseReg Random V1data Finetune Context1700 Frame16k Ctx7500"
report() {
  local dirs=() m
  for m in $GEN; do dirs+=("out/gen_abl/$m"); done
  PYTHONPATH=src python benchmarks/generalisation.py report "${dirs[@]}" --out docs/generalisation
}
GEN="$GEN Deform16k"; report
paired Deform16k Frame16k Old
# memorisation of LABEL (run RUN; trained on DATA with feature cache CACHE, by default the
# version 2.1 set): 200 of its training sequences, then the version 2.1 test split (seed 1; in
# distribution for every version 2.1 model, and no training scene of any)
memo() {
  OMP_NUM_THREADS=1 QUACAMFM_DATA=${3:-data/synth_deform} PYTHONPATH=src \
    python benchmarks/diagnostics/train_eval.py $2 ${4:-data/feature_cache_deform}
  quacamfm eval --method $1=quacamfm:$2 --data synthetic:data/synth_deform:seen \
    --frames 10 --max-sequences 25 --protocol posediffusion --no-plots --out out/gen_abl_v21test/$1
}
# steps and solver of LABEL (run RUN) on the held-out style, side by side, one thread each, into
# out/sweep_NAME_{steps,solver10}_heldout
sweeps() {
  quacamfm eval --method $1=quacamfm:$2 --data synthetic:data/synth_proc:unseen \
    --frames 10 --sweep steps=10,20,30,50,80 --protocol posediffusion --no-plots \
    --out out/sweep_$3_steps_heldout &
  quacamfm eval --method $1=quacamfm:$2 --data synthetic:data/synth_proc:unseen \
    --frames 10 --steps 10 --sweep solver=euler,heun --protocol posediffusion --no-plots \
    --out out/sweep_$3_solver10_heldout &
  wait
}
memo Deform16k runs/v21_frame
sweeps Deform16k runs/v21_frame deform
# 8. the paper's claims on the version 2.1 data (docs/generalisation/claims_v21.md): QuacamFM,
#    QuacamFM-lerp, PoseReg and Diffusion, the frame trunk (preset cpu_proc) at the arm budget
#    (2,000 steps of at most 64 images, one thread each, two at a time); scored on the version
#    2.0 test split (seen capture types, 25 each), the held-out style (100) and the v1 renderer
A21="$D21 --steps 2000 --set data.images_per_batch=64"
OMP_NUM_THREADS=1 quacamfm train $A21 --out runs/abl21_quacamfm &
OMP_NUM_THREADS=1 quacamfm train $A21 --out runs/abl21_lerp --rotation-path lerp &
wait
OMP_NUM_THREADS=1 quacamfm train $A21 --out runs/abl21_posereg --method posereg &
OMP_NUM_THREADS=1 quacamfm train $A21 --out runs/abl21_diffusion --method diffusion &
wait
ev21() {
  PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_abl21/$1 --method "$1=$2" \
    --sets proc,v1 --max-sequences 25
  PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_abl21/$1 --method "$1=$2" \
    --sets heldout --max-sequences 100
}
(OMP_NUM_THREADS=1 ev21 QuacamFM quacamfm:runs/abl21_quacamfm
 OMP_NUM_THREADS=1 ev21 Lerp quacamfm-lerp:runs/abl21_lerp) &
(OMP_NUM_THREADS=1 ev21 Diffusion diffusion:runs/abl21_diffusion
 OMP_NUM_THREADS=1 ev21 PoseReg posereg:runs/abl21_posereg) &
wait
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_abl21/{QuacamFM,Lerp,PoseReg,Diffusion} \
  --out docs/generalisation/claims_v21
# 9. the comparison lever (docs/generalisation/correlation.md): Deform16k's recipe, data and steps
#    with the cell-correlation embedding on (model.correlation=true), alone with two threads
OMP_NUM_THREADS=2 quacamfm train $D21 --out runs/v21_corr --set model.correlation=true
OMP_NUM_THREADS=1 ev Corr16k quacamfm:runs/v21_corr
paired Corr16k Deform16k Old
GEN="$GEN Corr16k"; report
memo Corr16k runs/v21_corr
# 10. the rest of the training budget (docs/generalisation/deform.md, Deform24k): Deform16k's
#     command with 24,000 steps, alone with two threads
OMP_NUM_THREADS=2 quacamfm train $D21 --out runs/v21_frame24k --steps 24000
OMP_NUM_THREADS=1 ev Deform24k quacamfm:runs/v21_frame24k
GEN="$GEN Deform24k"; report
paired Deform24k Deform16k Old
memo Deform24k runs/v21_frame24k
sweeps Deform24k runs/v21_frame24k deform24k
# 11. more sequences (docs/generalisation/large.md): version 2.1 at 1.8 x the sequences (preset
#     proc_deform_large, seed 2: no scene of it is a test scene of the seed 0 or seed 1 sets), and
#     Deform24k's command on it (its first run builds the feature cache), alone with two threads
quacamfm synth data/synth_deform_large --preset proc_deform_large --seed 2 --workers 2
OMP_NUM_THREADS=2 quacamfm train --preset cpu_proc --data data/synth_deform_large \
  --set feature_cache_dir=data/feature_cache_deform_large --set data.n_range=[3,12] \
  --out runs/v21_large24k --steps 24000
OMP_NUM_THREADS=1 ev Large24k quacamfm:runs/v21_large24k
GEN="$GEN Large24k"; report
paired Large24k Deform24k Old
memo Large24k runs/v21_large24k data/synth_deform_large data/feature_cache_deform_large
sweeps Large24k runs/v21_large24k large24k
# Large24k against Deform24k item by item on the version 2.1 test split (memo's output, viewed
# as a set folder `v21test` for the paired script)
# link_v21test ROOT LABEL...: ROOT/LABEL/v21test -> memo's output for LABEL
link_v21test() {
  local root=$1 m; shift
  for m in "$@"; do
    mkdir -p "$root/$m" && ln -sfn "$PWD/out/gen_abl_v21test/$m" "$root/$m/v21test"
  done
}
link_v21test out/paired_v21test Large24k Deform24k
python benchmarks/generalisation_paired.py out/paired_v21test/Large24k out/paired_v21test/Deform24k \
  --sets v21test --out docs/generalisation/paired_large24k_deform24k_v21test.md
# 12. the backbone lever (docs/generalisation/xfeat.md): Deform16k's command with XFeat's
#     matching descriptors (backbone xfeat: 64 channels, the same 4 x 4 grid and scales) in place
#     of EfficientNet-Lite0's block4 map, and Deform16k itself re-run as its control, side by side
#     with one thread each (the data regenerated from section 7's command first: 363 MB, as then).
#     Scored on the held-out style (its category alone regenerated at seed 0 is enough), the
#     version 2.1 test split and the real photos.
quacamfm synth data/synth_proc --preset proc --seed 0 --workers 2 --categories heldout_object
# (a later --set of a key overrides an earlier one: D21's feature cache is replaced)
XF="$D21 --set model.backbone=xfeat --set model.backbone_layer=null \
  --set feature_cache_dir=data/feature_cache_deform_xfeat"
OMP_NUM_THREADS=1 quacamfm train $XF --out runs/v21_xfeat &
OMP_NUM_THREADS=1 quacamfm train $D21 --out runs/v21_frame &
wait
evx() {
  PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_x/$1 --method "$1=$2" \
    --sets heldout,apple,fox --max-sequences 100
}
(OMP_NUM_THREADS=1 evx XFeat16k quacamfm:runs/v21_xfeat; memo XFeat16k runs/v21_xfeat \
  data/synth_deform data/feature_cache_deform_xfeat) &
(OMP_NUM_THREADS=1 evx Deform16k quacamfm:runs/v21_frame; memo Deform16k runs/v21_frame) &
wait
OMP_NUM_THREADS=1 evx Old quacamfm:src/quacamfm/assets/quacamfm_cpu.pt
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/{Old,Deform16k,XFeat16k} \
  --out docs/generalisation/xfeat
link_v21test out/gen_x XFeat16k Deform16k
python benchmarks/generalisation_paired.py out/gen_x/XFeat16k out/gen_x/Deform16k \
  --sets heldout,v21test --out docs/generalisation/paired_xfeat16k_deform16k.md
python benchmarks/generalisation_paired.py out/gen_x/XFeat16k out/gen_x/Old \
  --sets heldout --out docs/generalisation/paired_xfeat16k_old.md
# the real photos described against the training capture types (docs/generalisation/xfeat.md)
QUACAMFM_DATA=data/synth_deform PYTHONPATH=src python benchmarks/diagnostics/viewpoint_spread.py \
  /work/shared/data/real/co3d_apple /work/shared/data/real/fox
# XFeat16k with an 8 x 8 grid of XFeat cells (4,096-D per frame) instead of 4 x 4, alone with two
# threads (its own feature cache)
XF8="$XF --set model.feature_grid=8 --set feature_cache_dir=data/feature_cache_deform_xfeat8"
OMP_NUM_THREADS=2 quacamfm train $XF8 --out runs/v21_xfeat8
OMP_NUM_THREADS=1 evx XFeat8x8 quacamfm:runs/v21_xfeat8
memo XFeat8x8 runs/v21_xfeat8 data/synth_deform data/feature_cache_deform_xfeat8
link_v21test out/gen_x XFeat8x8
python benchmarks/generalisation_paired.py out/gen_x/XFeat8x8 out/gen_x/Deform16k \
  --sets heldout,v21test --out docs/generalisation/paired_xfeat8x8_deform16k.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/{Old,Deform16k,XFeat16k,XFeat8x8} \
  --out docs/generalisation/xfeat
# 13. the capture lever (docs/generalisation/arc.md): version 2.2 (preset proc_arc) is version
#     2.1 with the object orbits on arcs from a tenth of a turn to a full turn and lenses down
#     to 23 degrees across the shorter side; at the same seed its scenes, textures and
#     photometry are version 2.1's, and every capture type but the object orbits is version
#     2.1's draw for draw. Deform16k's command on it (Arc16k; its first run builds the feature
#     cache), compared with the Deform16k re-run of section 12 as its control
quacamfm synth data/synth_arc --preset proc_arc --seed 1 --workers 2
ARC="$D21 --data data/synth_arc --set feature_cache_dir=data/feature_cache_arc"
# and XFeat16k's command on it (ArcXFeat16k), side by side with one thread each
AXF="$ARC --set model.backbone=xfeat --set model.backbone_layer=null \
  --set feature_cache_dir=data/feature_cache_arc_xfeat"
OMP_NUM_THREADS=1 quacamfm train $ARC --out runs/v22_arc &
OMP_NUM_THREADS=1 quacamfm train $AXF --out runs/v22_arc_xfeat &
wait
(OMP_NUM_THREADS=1 evx Arc16k quacamfm:runs/v22_arc
 memo Arc16k runs/v22_arc data/synth_arc data/feature_cache_arc) &
(OMP_NUM_THREADS=1 evx ArcXFeat16k quacamfm:runs/v22_arc_xfeat
 memo ArcXFeat16k runs/v22_arc_xfeat data/synth_arc data/feature_cache_arc_xfeat) &
wait
# the four models on the version 2.2 test split (its object orbits are partial arcs and narrower
# lenses more often; the other capture types are the version 2.1 test split's), as a set
# folder `v22test`
for m in Arc16k=runs/v22_arc Deform16k=runs/v21_frame ArcXFeat16k=runs/v22_arc_xfeat \
  XFeat16k=runs/v21_xfeat; do
  quacamfm eval --method ${m%%=*}=quacamfm:${m#*=} --data synthetic:data/synth_arc:seen \
    --frames 10 --max-sequences 25 --protocol posediffusion --no-plots \
    --out out/gen_x/${m%%=*}/v22test
done
link_v21test out/gen_x Arc16k ArcXFeat16k
python benchmarks/generalisation_paired.py out/gen_x/Arc16k out/gen_x/Deform16k \
  --sets heldout,v21test,v22test --out docs/generalisation/paired_arc16k_deform16k.md
python benchmarks/generalisation_paired.py out/gen_x/ArcXFeat16k out/gen_x/XFeat16k \
  --sets heldout,v21test,v22test --out docs/generalisation/paired_arcxfeat16k_xfeat16k.md
python benchmarks/generalisation_paired.py out/gen_x/Arc16k out/gen_x/Old \
  --sets heldout --out docs/generalisation/paired_arc16k_old.md
PYTHONPATH=src python benchmarks/generalisation.py report \
  out/gen_x/{Old,Deform16k,XFeat16k,XFeat8x8,Arc16k,ArcXFeat16k} --out docs/generalisation/arc
# a robustness check of the real-photo figures, not the protocol (which is seeds 0-4): 20 random
# subsets of 10 (seeds 0-19; the first five are the protocol's) for three models
for m in Arc16k=runs/v22_arc Deform16k=runs/v21_frame Old=src/quacamfm/assets/quacamfm_cpu.pt; do
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_x20/${m%%=*} \
    --method "${m%%=*}=quacamfm:${m#*=}" --sets apple,fox --draws 20
done
# the new training captures described as in section 12
QUACAMFM_DATA=data/synth_arc PYTHONPATH=src python benchmarks/diagnostics/viewpoint_spread.py \
  /work/shared/data/real/co3d_apple /work/shared/data/real/fox
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x20/{Old,Deform16k,Arc16k} \
  --out docs/generalisation/arc/draws20
# Arc16k with another training seed (--seed 1: model init, sampler and flow noise; the same data
# and feature cache), alone with two threads: how much of its real-photo gain is the seed's
OMP_NUM_THREADS=2 quacamfm train $ARC --out runs/v22_arc_seed1 --seed 1
OMP_NUM_THREADS=1 evx Arc16kSeed1 quacamfm:runs/v22_arc_seed1
OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_x20/Arc16kSeed1 \
  --method "Arc16kSeed1=quacamfm:runs/v22_arc_seed1" --sets apple,fox --draws 20
python benchmarks/generalisation_paired.py out/gen_x/Arc16kSeed1 out/gen_x/Deform16k \
  --sets heldout --out docs/generalisation/paired_arc16kseed1_deform16k.md
PYTHONPATH=src python benchmarks/generalisation.py report \
  out/gen_x20/{Old,Deform16k,Arc16k,Arc16kSeed1} --out docs/generalisation/arc/draws20
# 14. the lens lever (docs/generalisation/focal.md): Arc16k's command with the focal length as an
#     input of every frame token (model.focal_input: log(fx, fy) in NDC of the crop, from the
#     item's intrinsics; FocalArc16k), and a second seed of the version 2.1 control
#     (Deform16kSeed1), so that the capture lever has two seeds a side; one thread each, side by
#     side; then FocalArc16k with --seed 1 alone with two threads (FocalArc16kSeed1)
OMP_NUM_THREADS=1 quacamfm train $D21 --out runs/v21_frame_seed1 --seed 1 &
OMP_NUM_THREADS=1 quacamfm train $ARC --set model.focal_input=true --out runs/v22_arc_focal &
wait
OMP_NUM_THREADS=2 quacamfm train $ARC --set model.focal_input=true --out runs/v22_arc_focal_seed1 \
  --seed 1
# every model of the comparison on the held-out style (100 items), the version 2.1 and 2.2 test
# splits (25 sequences each) and 20 subsets of each real set (the first five are the protocol's,
# linked into out/gen_x/LABEL), and its memorisation gap
# evreal LABEL METHOD: the held-out style and the 20 real subsets of a method spec
evreal() {
  local label=$1 method=$2 s
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_x/$label \
    --method "$label=$method" --sets heldout --max-sequences 100
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_x20/$label \
    --method "$label=$method" --sets apple,fox --draws 20
  for s in 0 1 2 3 4; do
    ln -sfn "$PWD/out/gen_x20/$label/apple_seed$s" out/gen_x/$label/apple_seed$s
    ln -sfn "$PWD/out/gen_x20/$label/fox_seed$s" out/gen_x/$label/fox_seed$s
  done
}
evf() {
  local label=$1 run=$2 data=$3 cache=$4 v
  evreal $label quacamfm:$run
  for v in v21test=data/synth_deform v22test=data/synth_arc; do
    [ -f out/gen_x/$label/${v%%=*}/metrics.json ] || OMP_NUM_THREADS=1 quacamfm eval \
      --method $label=quacamfm:$run --data synthetic:${v#*=}:seen --frames 10 --max-sequences 25 \
      --protocol posediffusion --no-plots --out out/gen_x/$label/${v%%=*}
  done
  OMP_NUM_THREADS=1 QUACAMFM_DATA=$data PYTHONPATH=src \
    python benchmarks/diagnostics/train_eval.py $run $cache
  PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/$label --out out/gen_x/$label
}
evf Deform16kSeed1 runs/v21_frame_seed1 data/synth_deform data/feature_cache_deform &
evf FocalArc16k runs/v22_arc_focal data/synth_arc data/feature_cache_arc &
wait
evf Arc16kSeed1 runs/v22_arc_seed1 data/synth_arc data/feature_cache_arc  # adds its test splits
evf FocalArc16kSeed1 runs/v22_arc_focal_seed1 data/synth_arc data/feature_cache_arc
# FocalArc16k on the real photos with the photo reader's focal guess instead of the calibration
OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_x20g/FocalArc16k \
  --method "FocalArc16k=quacamfm:runs/v22_arc_focal" --sets apple,fox --draws 20 \
  --extra --focal-guess 1.2
# how far FocalArc16k's answers move with the focal lengths halved and doubled
for spec in synthetic:data/synth_proc:unseen; do
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/diagnostics/focal_sensitivity.py \
    runs/v22_arc_focal $spec --items 50
done
for set in fox co3d_apple; do
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/diagnostics/focal_sensitivity.py \
    runs/v22_arc_focal photos:/work/shared/data/real/$set/images --items 20 --seeds 0-19
done
for pair in FocalArc16k:Arc16k FocalArc16k:Arc16kSeed1 FocalArc16kSeed1:Arc16kSeed1 \
  FocalArc16kSeed1:Arc16k Deform16kSeed1:Deform16k Arc16kSeed1:Deform16kSeed1; do
  python benchmarks/generalisation_paired.py out/gen_x/${pair%%:*} out/gen_x/${pair#*:} \
    --sets heldout,v21test,v22test \
    --out docs/generalisation/paired_$(echo ${pair%%:*}_${pair#*:} | tr A-Z a-z).md
done
python benchmarks/generalisation_paired.py out/gen_x/FocalArc16k out/gen_x/Old --sets heldout \
  --out docs/generalisation/paired_focalarc16k_old.md
PYTHONPATH=src python benchmarks/generalisation.py report \
  out/gen_x/{Old,Deform16k,Deform16kSeed1,Arc16k,Arc16kSeed1,FocalArc16k,FocalArc16kSeed1} \
  --out docs/generalisation/focal
PYTHONPATH=src python benchmarks/generalisation.py report \
  out/gen_x20/{Old,Deform16k,Deform16kSeed1,Arc16k,Arc16kSeed1,FocalArc16k,FocalArc16kSeed1} \
  --out docs/generalisation/focal/draws20
# the real photos subset by subset (20 subsets; generalisation_paired.py --subsets)
for pair in FocalArc16k:Arc16k FocalArc16k:Arc16kSeed1 FocalArc16kSeed1:Arc16kSeed1 \
  FocalArc16kSeed1:Arc16k Deform16kSeed1:Deform16k Arc16kSeed1:Deform16kSeed1 Arc16k:Deform16k \
  Arc16kSeed1:Arc16k Deform16kSeed1:Arc16k; do
  python benchmarks/generalisation_paired.py out/gen_x20/${pair%%:*} out/gen_x20/${pair#*:} \
    --subsets apple,fox \
    --out docs/generalisation/focal/subsets_$(echo ${pair%%:*}_${pair#*:} | tr A-Z a-z).md
done
# the capture lever pooled over the two seeds a side (each subset's mean over the seeds), then
# the lens input against none
python benchmarks/generalisation_pooled.py Arc16k,Arc16kSeed1 Deform16k,Deform16kSeed1
python benchmarks/generalisation_pooled.py FocalArc16k,FocalArc16kSeed1 Arc16k,Arc16kSeed1
# 15. the mirror lever (docs/generalisation/mirror.md), on a fresh checkout (data regenerated
#     from sections 13 and 12's commands): Arc16k's command with data.mirror=0.5 (half the
#     training items are the left-right mirror images of their scenes, with the mirrored
#     cameras; its own feature cache holds both crops of every frame; MirrorArc16k), and Arc16k
#     itself re-run at the same seed as its control (it should reproduce its recorded figures),
#     one thread each, side by side; then both again with --seed 1 and with --seed 2 (the
#     caches exist now); and the no-motion floor (method `static`)
quacamfm synth data/synth_arc --preset proc_arc --seed 1 --workers 2
quacamfm synth data/synth_proc --preset proc --seed 0 --workers 1 --categories heldout_object
ARC="--preset cpu_proc --data data/synth_arc --set feature_cache_dir=data/feature_cache_arc \
  --set data.n_range=[3,12]"
OMP_NUM_THREADS=1 quacamfm train $ARC --out runs/v22_arc &
OMP_NUM_THREADS=1 quacamfm train $ARC --set data.mirror=0.5 \
  --set feature_cache_dir=data/feature_cache_arc_mirror --out runs/v22_arc_mirror &
wait
OMP_NUM_THREADS=1 quacamfm train $ARC --seed 1 --out runs/v22_arc_seed1 &
OMP_NUM_THREADS=1 quacamfm train $ARC --set data.mirror=0.5 --seed 1 \
  --set feature_cache_dir=data/feature_cache_arc_mirror --out runs/v22_arc_mirror_seed1 &
wait
OMP_NUM_THREADS=1 quacamfm train $ARC --seed 2 --out runs/v22_arc_seed2 &
OMP_NUM_THREADS=1 quacamfm train $ARC --set data.mirror=0.5 --seed 2 \
  --set feature_cache_dir=data/feature_cache_arc_mirror --out runs/v22_arc_mirror_seed2 &
wait
# every model on the held-out style (100 items), the version 2.2 test split (25 sequences per
# capture type), 20 subsets of each real set (the first five, the protocol's, linked into
# out/gen_x/LABEL), and its memorisation gap (200 training sequences)
evm() {
  local label=$1 run=$2
  evreal $label $run
  OMP_NUM_THREADS=1 quacamfm eval --method $label=$run --data synthetic:data/synth_arc:seen \
    --frames 10 --max-sequences 25 --protocol posediffusion --no-plots \
    --out out/gen_x/$label/v22test
  PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/$label --out out/gen_x/$label
}
evm Static static
evm Arc16k quacamfm:runs/v22_arc &
evm MirrorArc16k quacamfm:runs/v22_arc_mirror &
wait
evm Arc16kSeed1 quacamfm:runs/v22_arc_seed1 &
evm MirrorArc16kSeed1 quacamfm:runs/v22_arc_mirror_seed1 &
wait
evm Arc16kSeed2 quacamfm:runs/v22_arc_seed2 &
evm MirrorArc16kSeed2 quacamfm:runs/v22_arc_mirror_seed2 &
wait
# memorisation: 200 training sequences, plain crops (the plain cache serves both runs: the
# mirror run's standardisation statistics are in its checkpoint)
for run in v22_arc v22_arc_mirror v22_arc_seed1 v22_arc_mirror_seed1 v22_arc_seed2 \
  v22_arc_mirror_seed2; do
  OMP_NUM_THREADS=1 QUACAMFM_DATA=data/synth_arc PYTHONPATH=src \
    python benchmarks/diagnostics/train_eval.py runs/$run data/feature_cache_arc
done
for pair in MirrorArc16k:Arc16k MirrorArc16kSeed1:Arc16kSeed1 MirrorArc16kSeed2:Arc16kSeed2; do
  n=$(echo ${pair%%:*}_${pair#*:} | tr A-Z a-z)
  python benchmarks/generalisation_paired.py out/gen_x/${pair%%:*} out/gen_x/${pair#*:} \
    --sets heldout,v22test --out docs/generalisation/paired_$n.md
  python benchmarks/generalisation_paired.py out/gen_x20/${pair%%:*} out/gen_x20/${pair#*:} \
    --subsets apple,fox --out docs/generalisation/mirror/subsets_$n.md
done
PYTHONPATH=src python benchmarks/generalisation.py report \
  out/gen_x/{Static,Arc16k,Arc16kSeed1,Arc16kSeed2,MirrorArc16k,MirrorArc16kSeed1,MirrorArc16kSeed2} \
  --out docs/generalisation/mirror
PYTHONPATH=src python benchmarks/generalisation.py report \
  out/gen_x20/{Static,Arc16k,Arc16kSeed1,Arc16kSeed2,MirrorArc16k,MirrorArc16kSeed1,MirrorArc16kSeed2} \
  --out docs/generalisation/mirror/draws20
# the mirror lever pooled over the seeds (each subset's mean over the seeds): two a side, three
python benchmarks/generalisation_pooled.py MirrorArc16k,MirrorArc16kSeed1 Arc16k,Arc16kSeed1
python benchmarks/generalisation_pooled.py MirrorArc16k,MirrorArc16kSeed1,MirrorArc16kSeed2 \
  Arc16k,Arc16kSeed1,Arc16kSeed2
# where the relative rotations go wrong (size against axis), 20 items of each set
for m in static quacamfm:runs/v22_arc quacamfm:runs/v22_arc_mirror; do
  for spec in synthetic:data/synth_proc:unseen photos:/work/shared/data/real/co3d_apple/images \
    photos:/work/shared/data/real/fox/images; do
    OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/diagnostics/angle_bias.py $m $spec \
      --items 20 --seeds 0-19
  done
done
# 16. test-time aggregation (docs/generalisation/aggregation.md), no training: the consensus of
#     K = 6 hypotheses of one model, ensembles of the training seeds (`ensemble:`), and the
#     model on the mirror images of the crops (`mirrored:`), on the runs of section 15. Every
#     spec below is one method with 6 hypotheses; its first is the consensus.
a0=quacamfm:runs/v22_arc; a1=quacamfm:runs/v22_arc_seed1; a2=quacamfm:runs/v22_arc_seed2
m0=quacamfm:runs/v22_arc_mirror; m1=quacamfm:runs/v22_arc_mirror_seed1
m2=quacamfm:runs/v22_arc_mirror_seed2; old=quacamfm:src/quacamfm/assets/quacamfm_cpu.pt
E3="ensemble:$a0+$a1+$a2"; M3="ensemble:$m0+$m1+$m2"
M3T="consensus:ensemble:$m0+mirrored:$m0+$m1+mirrored:$m1+$m2+mirrored:$m2"
TA="consensus:ensemble:$a0+mirrored:$a0"; TM="consensus:ensemble:$m0+mirrored:$m0"
OT="consensus:ensemble:$old+mirrored:$old"
# agg GROUP SET DATA [METHOD ...]: one eval of the methods into ${AGG:-out/gen_agg}/GROUP/SET,
# ${HYP:-6} hypotheses
agg() {
  local group=$1 set=$2 data=$3 max=100; shift 3
  [ $set = v22test ] && max=25
  OMP_NUM_THREADS=1 quacamfm eval "${@/#/--method=}" --data $data --frames 10 \
    --max-sequences $max --protocol posediffusion --no-plots --hypotheses ${HYP:-6} \
    --out ${AGG:-out/gen_agg}/$group/$set
}
H=synthetic:data/synth_proc:unseen; V=synthetic:data/synth_arc:seen
agg ens heldout $H C3=consensus:$a0 E3=consensus:$E3 M3=consensus:$M3 E6=consensus:$E3+${M3#*:}
agg ctrl heldout $H CA1=consensus:$a1 CA2=consensus:$a2 CM0=consensus:$m0 CM1=consensus:$m1 \
  CM2=consensus:$m2
agg old heldout $H Old6=consensus:$old
agg tta heldout $H MA=mirrored:$a0 TA=$TA TM=$TM
agg tta2 heldout $H M3T=$M3T OldT=$OT
agg ens v22test $V C3=consensus:$a0 CM=consensus:$m0 E3=consensus:$E3 M3=consensus:$M3 \
  E6=consensus:$E3+${M3#*:}
agg tta v22test $V TA=$TA TM=$TM M3T=$M3T
OMP_NUM_THREADS=1 quacamfm eval --method Old=$old --data $H --frames 10 --max-sequences 100 \
  --protocol posediffusion --no-plots --out out/gen_agg/old1/heldout
# the real photos, 20 subsets each (one run per group: a finished subset is not run again)
g20() { local out=$1; shift  # g20 OUT [METHOD ...], ${HYP:-6} hypotheses
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out $out \
    "${@/#/--method=}" --sets apple,fox --draws 20 --extra --hypotheses ${HYP:-6}
}
g20 out/gen_ens20 C3=consensus:$a0 CM=consensus:$m0 E3=consensus:$E3 M3=consensus:$M3 \
  E6=consensus:$E3+${M3#*:}
g20 out/gen_ens20_old Old6=consensus:$old
g20 out/gen_tta20 TA=$TA TM=$TM M3T=$M3T OldT=$OT
# item by item (held-out style) and subset by subset (real photos)
P=benchmarks/generalisation_paired.py
{
  python $P out/gen_agg/ens out/gen_x/Arc16k --sets heldout --label-a C3 --any-hypotheses
  python $P out/gen_agg/ctrl out/gen_x/MirrorArc16k --sets heldout --label-a CM0 --any-hypotheses
  python $P out/gen_agg/old out/gen_agg/old1 --sets heldout --any-hypotheses
  python $P out/gen_agg/tta out/gen_x/Arc16k --sets heldout --label-a MA --any-hypotheses
  python $P out/gen_agg/tta out/gen_agg/ens --sets heldout --label-a TA --label-b C3
  python $P out/gen_agg/tta out/gen_agg/ctrl --sets heldout --label-a TM --label-b CM0
  python $P out/gen_agg/tta out/gen_agg/tta --sets heldout --label-a TM --label-b TA
  python $P out/gen_agg/tta out/gen_agg/ctrl --sets heldout --label-a TA --label-b CM0
  python $P out/gen_agg/tta2 out/gen_agg/old --sets heldout --label-a OldT
  python $P out/gen_agg/tta2 out/gen_agg/tta --sets heldout --label-a M3T --label-b TM
  python $P out/gen_agg/ens out/gen_agg/ens --sets heldout,v22test --label-a E3 --label-b C3
  python $P out/gen_agg/ens out/gen_agg/ctrl --sets heldout --label-a M3 --label-b CM0
  for x in "gen_tta20 gen_ens20 TA C3" "gen_tta20 gen_ens20 TM CM" "gen_ens20 gen_ens20 E3 C3" \
    "gen_ens20 gen_ens20 M3 CM" "gen_ens20 gen_ens20 CM C3" "gen_tta20 gen_ens20_old OldT Old6"; do
    set -- $x
    python $P out/$1 out/$2 --subsets apple,fox --label-a $3 --label-b $4
  done
} > docs/generalisation/aggregation/paired.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_agg/{old1,old,tta2,ens,ctrl,tta} \
  --out docs/generalisation/aggregation/synthetic
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_ens20_old out/gen_ens20 \
  out/gen_tta20 --out docs/generalisation/aggregation/draws20
# 17. two trained levers on version 2.2 (docs/generalisation/aggregation.md, "Two trained
#     levers"), one thread each, side by side: MirrorArc16k's command with 24,000 steps
#     (MirrorArc24k: with mirror images memorising less, does the rest of the budget pay?), and
#     Arc16k's command with relative features (RelArc16k: each frame's feature minus the
#     sample's mean, so the trunk sees what differs between the frames, not what they show)
OMP_NUM_THREADS=1 quacamfm train $ARC --set data.mirror=0.5 \
  --set feature_cache_dir=data/feature_cache_arc_mirror --steps 24000 \
  --out runs/v22_arc_mirror24k &
OMP_NUM_THREADS=1 quacamfm train $ARC --set model.feature_relative=true --out runs/v22_arc_rel &
wait
evm MirrorArc24k quacamfm:runs/v22_arc_mirror24k &
evm RelArc16k quacamfm:runs/v22_arc_rel &
wait
for run in v22_arc_mirror24k v22_arc_rel; do
  OMP_NUM_THREADS=1 QUACAMFM_DATA=data/synth_arc PYTHONPATH=src \
    python benchmarks/diagnostics/train_eval.py runs/$run data/feature_cache_arc
done
r24=quacamfm:runs/v22_arc_mirror24k; rel=quacamfm:runs/v22_arc_rel
agg lev heldout $H TM24=consensus:ensemble:$r24+mirrored:$r24 \
  TRel=consensus:ensemble:$rel+mirrored:$rel
g20 out/gen_lev20 TM24=consensus:ensemble:$r24+mirrored:$r24 \
  TRel=consensus:ensemble:$rel+mirrored:$rel
# the embedded model's first hypothesis on the 20 subsets (for the export condition)
OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_x20/Old \
  --method Old=$old --sets apple,fox --draws 20
{
  python $P out/gen_x/MirrorArc24k out/gen_x/MirrorArc16k --sets heldout,v22test
  python $P out/gen_x/RelArc16k out/gen_x/Arc16k --sets heldout,v22test
  python $P out/gen_x20/MirrorArc24k out/gen_x20/MirrorArc16k --subsets apple,fox
  python $P out/gen_x20/RelArc16k out/gen_x20/Arc16k --subsets apple,fox
  python $P out/gen_agg/lev out/gen_agg/tta --sets heldout --label-a TM24 --label-b TM
  python $P out/gen_agg/lev out/gen_agg/tta --sets heldout --label-a TRel --label-b TA
  python $P out/gen_lev20 out/gen_tta20 --subsets apple,fox --label-a TM24 --label-b TM
  python $P out/gen_lev20 out/gen_tta20 --subsets apple,fox --label-a TRel --label-b TA
  python $P out/gen_x/MirrorArc24k out/gen_agg/ctrl --sets heldout --label-b CM0 --any-hypotheses
  python $P out/gen_agg/lev out/gen_x/MirrorArc24k --sets heldout --label-a TM24 --any-hypotheses
  python $P out/gen_x/RelArc16k out/gen_agg/old1 --sets heldout
  python $P out/gen_x20/RelArc16k out/gen_x20/Old --subsets apple,fox
} > docs/generalisation/aggregation/paired_levers.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/{MirrorArc24k,RelArc16k} \
  out/gen_agg/lev --out docs/generalisation/aggregation/levers
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x20/{MirrorArc24k,RelArc16k,Old} \
  out/gen_lev20 --out docs/generalisation/aggregation/levers_draws20
# the replication check of RelArc16k, fixed before its result (aggregation.md, "Not
# re-exported"): the same command with --seed 1, scored like the others and against the
# embedded model
OMP_NUM_THREADS=1 quacamfm train $ARC --set model.feature_relative=true --seed 1 \
  --out runs/v22_arc_rel_seed1
evm RelArc16kSeed1 quacamfm:runs/v22_arc_rel_seed1
OMP_NUM_THREADS=1 QUACAMFM_DATA=data/synth_arc PYTHONPATH=src \
  python benchmarks/diagnostics/train_eval.py runs/v22_arc_rel_seed1 data/feature_cache_arc
{
  python $P out/gen_x/RelArc16kSeed1 out/gen_agg/old1 --sets heldout
  python $P out/gen_x20/RelArc16kSeed1 out/gen_x20/Old --subsets apple,fox
  python $P out/gen_x/RelArc16kSeed1 out/gen_x/Arc16kSeed1 --sets heldout,v22test
  python $P out/gen_x20/RelArc16kSeed1 out/gen_x20/Arc16kSeed1 --subsets apple,fox
} > docs/generalisation/aggregation/paired_rel_seed1.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/RelArc16kSeed1 \
  --out docs/generalisation/aggregation/rel_seed1
# aggregation against the first hypothesis of the same checkpoint on the real photos, subset by
# subset (--any-hypotheses: a consensus of 6 against a single draw)
for x in "gen_ens20 Arc16k C3" "gen_ens20 MirrorArc16k CM" "gen_tta20 Arc16k TA" \
  "gen_tta20 MirrorArc16k TM" "gen_ens20_old Old Old6" "gen_tta20 Old OldT" \
  "gen_lev20 MirrorArc24k TM24" "gen_lev20 RelArc16k TRel"; do
  set -- $x
  python $P out/$1 out/gen_x20/$2 --subsets apple,fox --label-a $3 --any-hypotheses; echo
done > docs/generalisation/aggregation/paired_first.md
# 18. MirrorArc24k at a second seed and at twice its steps (docs/generalisation/budget48k.md,
#     checks fixed before the results), one thread each, side by side
M24="$ARC --set data.mirror=0.5 --set feature_cache_dir=data/feature_cache_arc_mirror"
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 24000 --seed 1 \
  --out runs/v22_arc_mirror24k_seed1 &
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 48000 --out runs/v22_arc_mirror48k &
wait
evm MirrorArc24kSeed1 quacamfm:runs/v22_arc_mirror24k_seed1 &
evm MirrorArc48k quacamfm:runs/v22_arc_mirror48k &
wait
# memo LABEL RUN: memorisation of runs/RUN (200 training sequences of version 2.2), into
# out/gen_x/LABEL/train_eval.txt as it was run; threads from the caller's OMP_NUM_THREADS
memo() {
  QUACAMFM_DATA=data/synth_arc PYTHONPATH=src \
    python benchmarks/diagnostics/train_eval.py runs/$2 data/feature_cache_arc \
    > out/gen_x/$1/train_eval.txt
}
OMP_NUM_THREADS=1 memo MirrorArc24kSeed1 v22_arc_mirror24k_seed1
OMP_NUM_THREADS=1 memo MirrorArc48k v22_arc_mirror48k
OMP_NUM_THREADS=1 sweeps MirrorArc48k runs/v22_arc_mirror48k mirror48k
for x in steps solver10; do
  cp out/sweep_mirror48k_${x}_heldout/tables.md docs/generalisation/sweep_mirror48k_${x}_heldout.md
  cp out/sweep_mirror48k_${x}_heldout/metrics.json docs/generalisation/sweep_mirror48k_${x}_heldout.json
done
r48=quacamfm:runs/v22_arc_mirror48k; s1=quacamfm:runs/v22_arc_mirror24k_seed1
agg b24s1 heldout $H TM24Seed1=consensus:ensemble:$s1+mirrored:$s1
g20 out/gen_b24s1_20 TM24Seed1=consensus:ensemble:$s1+mirrored:$s1
agg b48 heldout $H TM48=consensus:ensemble:$r48+mirrored:$r48
agg b48 v22test $V TM48=consensus:ensemble:$r48+mirrored:$r48
g20 out/gen_b48_20 TM48=consensus:ensemble:$r48+mirrored:$r48
{
  python $P out/gen_x/MirrorArc24kSeed1 out/gen_x/MirrorArc16kSeed1 --sets heldout,v22test
  python $P out/gen_x20/MirrorArc24kSeed1 out/gen_x20/MirrorArc16kSeed1 --subsets apple,fox
  python $P out/gen_x20/MirrorArc24kSeed1 out/gen_x20/Old --subsets apple,fox
  python $P out/gen_x/MirrorArc24kSeed1 out/gen_x/MirrorArc24k --sets heldout,v22test
  python $P out/gen_agg/b24s1 out/gen_x/MirrorArc24kSeed1 --sets heldout --label-a TM24Seed1 --any-hypotheses
  python $P out/gen_agg/b24s1 out/gen_agg/lev --sets heldout --label-a TM24Seed1 --label-b TM24
  python $P out/gen_b24s1_20 out/gen_x20/MirrorArc24kSeed1 --subsets apple,fox \
    --label-a TM24Seed1 --any-hypotheses
  python $P out/gen_x/MirrorArc48k out/gen_x/MirrorArc24k --sets heldout,v22test
  python $P out/gen_x20/MirrorArc48k out/gen_x20/MirrorArc24k --subsets apple,fox
  python $P out/gen_agg/b48 out/gen_x/MirrorArc48k --sets heldout --label-a TM48 --any-hypotheses
  python $P out/gen_agg/b48 out/gen_agg/lev --sets heldout --label-a TM48 --label-b TM24
  python $P out/gen_b48_20 out/gen_x20/MirrorArc48k --subsets apple,fox --label-a TM48 \
    --any-hypotheses
  python $P out/gen_b48_20 out/gen_lev20 --subsets apple,fox --label-a TM48 --label-b TM24
  python $P out/gen_x/MirrorArc48k out/gen_agg/old1 --sets heldout
  python $P out/gen_x20/MirrorArc48k out/gen_x20/Old --subsets apple,fox
  python $P out/gen_x20/MirrorArc24k out/gen_x20/Old --subsets apple,fox
} > docs/generalisation/budget48k/paired.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/{MirrorArc24kSeed1,MirrorArc48k} \
  out/gen_agg/b24s1 out/gen_agg/b48 --out docs/generalisation/budget48k/synthetic
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x20/{MirrorArc24kSeed1,MirrorArc48k} \
  out/gen_b24s1_20 out/gen_b48_20 --out docs/generalisation/budget48k/draws20
# 19. the paper's claims on version 2.2 with mirror images (docs/generalisation/claims_v22.md,
#     fixed before the results): the four methods with MirrorArc24k's command at 8,000 steps,
#     one thread each, two at a time; scored on the held-out style and the v2.2 test split
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 8000 --out runs/c22_quacamfm &
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 8000 --rotation-path lerp --out runs/c22_lerp &
wait
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 8000 --method posereg --out runs/c22_posereg &
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 8000 --method diffusion --out runs/c22_diffusion &
wait
ev22() {
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_c22/$1 \
    --method "$1=$2" --sets heldout --max-sequences 100
  OMP_NUM_THREADS=1 quacamfm eval --method "$1=$2" --data $V --frames 10 --max-sequences 25 \
    --protocol posediffusion --no-plots --out out/gen_c22/$1/v22test
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out out/gen_c22/$1 \
    --method "$1=$2" --sets apple,fox --draws 5
}
(ev22 QuacamFM quacamfm:runs/c22_quacamfm; ev22 Lerp quacamfm-lerp:runs/c22_lerp) &
(ev22 Diffusion diffusion:runs/c22_diffusion; ev22 PoseReg posereg:runs/c22_posereg) &
wait
for m in Lerp Diffusion PoseReg; do
  python $P out/gen_c22/QuacamFM out/gen_c22/$m --sets heldout,v22test
done > docs/generalisation/claims_v22/paired.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_c22/{QuacamFM,Lerp,PoseReg,Diffusion} \
  --out docs/generalisation/claims_v22
# the claims runs with test-time aggregation on the held-out style (added after the results
# above, not one of the fixed rules): QuacamFM's consensus of 6 (CQ) and with mirror images
# (TQ), PoseReg with its mirror image (TP: its draws are identical, so 2 distinct answers)
Q=quacamfm:runs/c22_quacamfm; PR=posereg:runs/c22_posereg
agg c22q heldout $H CQ=consensus:$Q TQ=consensus:ensemble:$Q+mirrored:$Q &
agg c22p heldout $H TP=consensus:ensemble:$PR+mirrored:$PR &
wait
L=quacamfm-lerp:runs/c22_lerp; DF=diffusion:runs/c22_diffusion
agg c22l heldout $H TL=consensus:ensemble:$L+mirrored:$L &
agg c22d heldout $H TD=consensus:ensemble:$DF+mirrored:$DF &
wait
{
  python $P out/gen_agg/c22q out/gen_c22/QuacamFM --sets heldout --label-a CQ --any-hypotheses
  python $P out/gen_agg/c22q out/gen_c22/QuacamFM --sets heldout --label-a TQ --any-hypotheses
  python $P out/gen_agg/c22p out/gen_c22/PoseReg --sets heldout --label-a TP --any-hypotheses
  python $P out/gen_agg/c22q out/gen_c22/PoseReg --sets heldout --label-a TQ --any-hypotheses
  python $P out/gen_agg/c22q out/gen_agg/c22p --sets heldout --label-a TQ --label-b TP
  python $P out/gen_agg/c22q out/gen_agg/c22l --sets heldout --label-a TQ --label-b TL
  python $P out/gen_agg/c22q out/gen_agg/c22d --sets heldout --label-a TQ --label-b TD
} > docs/generalisation/claims_v22/paired_aggregation.md
# 20. two regularisers of the trunk on MirrorArc24k's command (docs/generalisation/dropout.md,
#     checks fixed before the results): dropout 0.1 inside the transformer (Drop24k) and
#     dropout 0.25 of the image-feature channels (FeatDrop24k), one thread each, side by side
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 24000 --set model.dropout=0.1 \
  --out runs/v22_arc_mirror24k_drop &
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 24000 --set model.feature_dropout=0.25 \
  --out runs/v22_arc_mirror24k_featdrop &
wait
evm Drop24k quacamfm:runs/v22_arc_mirror24k_drop &
evm FeatDrop24k quacamfm:runs/v22_arc_mirror24k_featdrop &
wait
OMP_NUM_THREADS=1 memo Drop24k v22_arc_mirror24k_drop
OMP_NUM_THREADS=1 memo FeatDrop24k v22_arc_mirror24k_featdrop
{
  for x in Drop24k FeatDrop24k; do
    python $P out/gen_x/$x out/gen_x/MirrorArc24k --sets heldout,v22test
    python $P out/gen_x20/$x out/gen_x20/MirrorArc24k --subsets apple,fox
    python $P out/gen_x20/$x out/gen_x20/Old --subsets apple,fox
  done
  python $P out/gen_x/FeatDrop24k out/gen_x/Drop24k --sets heldout,v22test
} > docs/generalisation/dropout/paired.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/{Drop24k,FeatDrop24k} \
  --out docs/generalisation/dropout/synthetic
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x20/{Drop24k,FeatDrop24k} \
  --out docs/generalisation/dropout/draws20
mkdir -p docs/generalisation/dropout/train_eval
for x in Drop24k FeatDrop24k; do
  cp out/gen_x/$x/train_eval.txt docs/generalisation/dropout/train_eval/$x.txt
done
# TM24 and TM24Seed1 on the v2.2 test split (left out in section 18; budget48k.md, last section)
r24=quacamfm:runs/v22_arc_mirror24k
agg tm24v v22test $V TM24=consensus:ensemble:$r24+mirrored:$r24 \
  TM24Seed1=consensus:ensemble:$s1+mirrored:$s1
# a deeper trunk (Deep24k: 6 layers instead of 4), added after the results above, its check
# fixed before its own (dropout.md, last section); alone with two threads
OMP_NUM_THREADS=2 quacamfm train $M24 --steps 24000 --set model.num_layers=6 \
  --out runs/v22_arc_mirror24k_deep
evm Deep24k quacamfm:runs/v22_arc_mirror24k_deep
OMP_NUM_THREADS=2 memo Deep24k v22_arc_mirror24k_deep
cp out/gen_x/Deep24k/train_eval.txt docs/generalisation/dropout/train_eval/Deep24k.txt
{
  python $P out/gen_x/Deep24k out/gen_x/MirrorArc24k --sets heldout,v22test
  python $P out/gen_x20/Deep24k out/gen_x20/MirrorArc24k --subsets apple,fox
  python $P out/gen_x20/Deep24k out/gen_x20/Old --subsets apple,fox
} > docs/generalisation/dropout/paired_deep.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/Deep24k \
  --out docs/generalisation/dropout/synthetic_deep
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x20/Deep24k \
  --out docs/generalisation/dropout/draws20_deep
# 21. depth at a second seed and at the paper's 8 layers (docs/generalisation/depth.md, checks
#     fixed before the results): Deep24kSeed1 and Deep8L24k, one thread each, side by side
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 24000 --set model.num_layers=6 --seed 1 \
  --out runs/v22_arc_mirror24k_deep_seed1 &
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 24000 --set model.num_layers=8 \
  --out runs/v22_arc_mirror24k_deep8 &
wait
# tmx LABEL RUN [NAME]: TM (the consensus of ${HYP:-6} hypotheses, half of them on the mirror
# images) of RUN, named NAME (TMLABEL), on the held-out style into ${AGG:-out/gen_agg}/LABEL and
# on the real photos over 20 subsets into ${AGG20:-out/gen_agg20}/LABEL
tmx() {
  local label=$1 run=$2 name=${3:-TM$1}
  agg $label heldout $H $name=consensus:ensemble:$run+mirrored:$run
  g20 ${AGG20:-out/gen_agg20}/$label $name=consensus:ensemble:$run+mirrored:$run
}
# the three deeper runs, LABEL:RUN
DEEP="Deep24k:v22_arc_mirror24k_deep Deep24kSeed1:v22_arc_mirror24k_deep_seed1
  Deep8L24k:v22_arc_mirror24k_deep8"
tmx Deep24k quacamfm:runs/v22_arc_mirror24k_deep
(evm Deep24kSeed1 quacamfm:runs/v22_arc_mirror24k_deep_seed1
 tmx Deep24kSeed1 quacamfm:runs/v22_arc_mirror24k_deep_seed1) &
(evm Deep8L24k quacamfm:runs/v22_arc_mirror24k_deep8
 tmx Deep8L24k quacamfm:runs/v22_arc_mirror24k_deep8) &
wait
OMP_NUM_THREADS=1 memo Deep24kSeed1 v22_arc_mirror24k_deep_seed1 &
OMP_NUM_THREADS=1 memo Deep8L24k v22_arc_mirror24k_deep8 &
wait
mkdir -p docs/generalisation/depth/train_eval
for x in Deep24kSeed1 Deep8L24k; do
  cp out/gen_x/$x/train_eval.txt docs/generalisation/depth/train_eval/$x.txt
done
# TM on the v2.2 test split (added after the held-out results; descriptive)
for x in $DEEP; do
  r=quacamfm:runs/${x#*:}
  agg ${x%%:*} v22test $V TM${x%%:*}=consensus:ensemble:$r+mirrored:$r
done
# item by item (held-out style, v2.2 test split) and subset by subset (real photos)
{
  python $P out/gen_x/Deep24kSeed1 out/gen_x/MirrorArc24kSeed1 --sets heldout,v22test
  python $P out/gen_x/Deep8L24k out/gen_x/MirrorArc24k --sets heldout,v22test
  python $P out/gen_x/Deep8L24k out/gen_x/Deep24k --sets heldout,v22test
  python $P out/gen_x/Deep24kSeed1 out/gen_x/Deep24k --sets heldout,v22test
  python $P out/gen_x/Deep8L24k out/gen_x/MirrorArc48k --sets heldout,v22test
  python $P out/gen_x/Deep24kSeed1 out/gen_x/MirrorArc48k --sets heldout,v22test
  python $P out/gen_x/Deep24k out/gen_x/MirrorArc48k --sets heldout,v22test
  python $P out/gen_x20/Deep24kSeed1 out/gen_x20/MirrorArc24kSeed1 --subsets apple,fox
  python $P out/gen_x20/Deep8L24k out/gen_x20/MirrorArc24k --subsets apple,fox
  for x in Deep24kSeed1 Deep8L24k; do
    python $P out/gen_x20/$x out/gen_x20/Old --subsets apple,fox
  done
} > docs/generalisation/depth/paired.md
{
  python $P out/gen_agg/Deep24k out/gen_agg/lev --sets heldout --label-a TMDeep24k --label-b TM24
  python $P out/gen_agg/Deep24kSeed1 out/gen_agg/b24s1 --sets heldout --label-a TMDeep24kSeed1 \
    --label-b TM24Seed1
  python $P out/gen_agg/Deep8L24k out/gen_agg/lev --sets heldout --label-a TMDeep8L24k --label-b TM24
  for x in Deep24k Deep24kSeed1 Deep8L24k; do
    python $P out/gen_agg/$x out/gen_x/$x --sets heldout --label-a TM$x --any-hypotheses
    python $P out/gen_agg/$x out/gen_agg/b48 --sets heldout --label-a TM$x --label-b TM48
    python $P out/gen_agg20/$x out/gen_x20/$x --subsets apple,fox --label-a TM$x --any-hypotheses
  done
  python $P out/gen_agg20/Deep24k out/gen_lev20 --subsets apple,fox --label-a TMDeep24k \
    --label-b TM24
  python $P out/gen_agg20/Deep24kSeed1 out/gen_b24s1_20 --subsets apple,fox \
    --label-a TMDeep24kSeed1 --label-b TM24Seed1
  python $P out/gen_agg20/Deep8L24k out/gen_lev20 --subsets apple,fox --label-a TMDeep8L24k \
    --label-b TM24
} > docs/generalisation/depth/paired_aggregation.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/{Deep24kSeed1,Deep8L24k} \
  --out docs/generalisation/depth/synthetic
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x20/{Deep24kSeed1,Deep8L24k} \
  --out docs/generalisation/depth/draws20
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_agg/{Deep24k,Deep24kSeed1,Deep8L24k} \
  --out docs/generalisation/depth/aggregation
PYTHONPATH=src python benchmarks/generalisation.py report \
  out/gen_agg20/{Deep24k,Deep24kSeed1,Deep8L24k} --out docs/generalisation/depth/aggregation_draws20
# steps and solver of Deep8L24k on the held-out style (as run, the two evals ran one after the
# other on one thread, beside the evaluation of Deep8L24k)
OMP_NUM_THREADS=1 sweeps Deep8L24k runs/v22_arc_mirror24k_deep8 deep8
for x in steps solver10; do
  cp out/sweep_deep8_${x}_heldout/tables.md docs/generalisation/sweep_deep8_${x}_heldout.md
  cp out/sweep_deep8_${x}_heldout/metrics.json docs/generalisation/sweep_deep8_${x}_heldout.json
done
# TM with 12 hypotheses (TM12, 6 of them on the mirror images; depth.md, rule fixed before its
# results): held-out style for the three deeper runs, real photos for Deep24k. The same
# commands ran in another order: the three held-out evals first, then Deep24k's real photos,
# then those of the other two, added after Deep24k's result
for x in $DEEP; do
  HYP=12 AGG=out/gen_agg12 AGG20=out/gen_agg12_20 tmx ${x%%:*} quacamfm:runs/${x#*:} TM12${x%%:*}
done
{
  for x in Deep24k Deep8L24k Deep24kSeed1; do
    python $P out/gen_agg12/$x out/gen_agg/$x --sets heldout --label-a TM12$x --label-b TM$x \
      --any-hypotheses
  done
  for x in Deep24k Deep8L24k Deep24kSeed1; do
    python $P out/gen_agg12_20/$x out/gen_agg20/$x --subsets apple,fox --label-a TM12$x \
      --label-b TM$x --any-hypotheses
  done
} > docs/generalisation/depth/paired_tm12.md
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_agg12/{Deep24k,Deep8L24k,Deep24kSeed1} \
  --out docs/generalisation/depth/tm12
PYTHONPATH=src python benchmarks/generalisation.py report \
  out/gen_agg12_20/{Deep24k,Deep8L24k,Deep24kSeed1} --out docs/generalisation/depth/tm12_draws20
# 22. eight layers at a second seed (docs/generalisation/depth8_seed1.md, checks fixed before
#     the results), from a snapshot of src, one thread, beside section 23's evaluations
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 24000 --set model.num_layers=8 --seed 1 \
  --out runs/v22_arc_mirror24k_deep8_seed1
R8=quacamfm:runs/v22_arc_mirror24k_deep8_seed1
# as run: two halves side by side, one thread each (the first hypothesis; TM and TM12), the
# two held-out TM evals in a third process once the first half had finished
(evm Deep8L24kSeed1 $R8
 OMP_NUM_THREADS=1 memo Deep8L24kSeed1 v22_arc_mirror24k_deep8_seed1) &
(g20 out/gen_agg20/Deep8L24kSeed1 TMDeep8L24kSeed1=consensus:ensemble:$R8+mirrored:$R8
 HYP=12 g20 out/gen_agg12_20/Deep8L24kSeed1 TM12Deep8L24kSeed1=consensus:ensemble:$R8+mirrored:$R8
 agg Deep8L24kSeed1 heldout $H TMDeep8L24kSeed1=consensus:ensemble:$R8+mirrored:$R8
 HYP=12 AGG=out/gen_agg12 agg Deep8L24kSeed1 heldout $H \
   TM12Deep8L24kSeed1=consensus:ensemble:$R8+mirrored:$R8) &
wait
# Deep8L24kSeed1: item by item, subset by subset, reports, config (depth8_seed1.md)
P=benchmarks/generalisation_paired.py
D=docs/generalisation/depth8_seed1
L=Deep8L24kSeed1
mkdir -p $D
{
  echo "## First hypothesis, item by item (held-out style, v2.2 test split)"
  python $P out/gen_x/$L out/gen_x/MirrorArc24kSeed1 --sets heldout,v22test
  python $P out/gen_x/$L out/gen_x/Deep24kSeed1 --sets heldout,v22test
  python $P out/gen_x/$L out/gen_x/Deep8L24k --sets heldout,v22test
  python $P out/gen_x/$L out/gen_x/MirrorArc48k --sets heldout,v22test
  echo; echo "## Real photos, 20 subsets"
  python $P out/gen_x20/$L out/gen_x20/MirrorArc24kSeed1 --subsets apple,fox
  python $P out/gen_x20/$L out/gen_x20/Deep24kSeed1 --subsets apple,fox
  python $P out/gen_x20/$L out/gen_x20/Old --subsets apple,fox
  echo; echo "## TM12 against TM (the second check: apple), and TM against the first hypothesis and TM24Seed1"
  python $P out/gen_agg12_20/$L out/gen_agg20/$L --subsets apple,fox --label-a TM12$L --label-b TM$L --any-hypotheses
  python $P out/gen_agg20/$L out/gen_x20/$L --subsets apple,fox --label-a TM$L --any-hypotheses
  python $P out/gen_agg/$L out/gen_x/$L --sets heldout --label-a TM$L --any-hypotheses
  python $P out/gen_agg/$L out/gen_agg/b24s1 --sets heldout --label-a TM$L --label-b TM24Seed1
  python $P out/gen_agg20/$L out/gen_b24s1_20 --subsets apple,fox --label-a TM$L --label-b TM24Seed1
  python $P out/gen_agg12/$L out/gen_agg/$L --sets heldout --label-a TM12$L --label-b TM$L --any-hypotheses
} > $D/paired.md 2>&1
G="env PYTHONPATH=src python benchmarks/generalisation.py report"
$G out/gen_x/$L --out $D/synthetic > /dev/null
$G out/gen_x20/$L --out $D/draws20 > /dev/null
$G out/gen_agg/$L --out $D/aggregation > /dev/null
$G out/gen_agg20/$L --out $D/aggregation_draws20 > /dev/null
$G out/gen_agg12/$L --out $D/tm12 > /dev/null
$G out/gen_agg12_20/$L --out $D/tm12_draws20 > /dev/null
mkdir -p $D/train_eval && cp out/gen_x/$L/train_eval.txt $D/train_eval/$L.txt
cp runs/v22_arc_mirror24k_deep8_seed1/config.json docs/generalisation/v22_arc_mirror24k_deep8_seed1_config.json
cp runs/v22_arc_mirror24k_deep8_seed1/metrics.csv docs/generalisation/v22_arc_mirror24k_deep8_seed1_metrics.csv
# 23. the prior's scale at sampling (docs/generalisation/prior_scale.md, rule fixed before the
#     results): selection on the v2.2 validation split, then the held-out style at every scale,
#     the real photos (20 subsets), the v2.2 test split and the embedded model at S* = 0.75
for x in $DEEP; do
  OMP_NUM_THREADS=1 quacamfm eval --method ${x%%:*}=quacamfm:runs/${x#*:} \
    --data synthetic:data/synth_arc:seen --split val --frames 10 \
    --sweep prior_scale=0,0.25,0.5,0.75,1 --protocol posediffusion --no-plots \
    --out out/prior_scale/val/${x%%:*}
done
for x in $DEEP; do
  OMP_NUM_THREADS=1 quacamfm eval --method ${x%%:*}=quacamfm:runs/${x#*:} --data $H \
    --frames 10 --max-sequences 100 --sweep prior_scale=0,0.25,0.5,0.75,1 \
    --protocol posediffusion --no-plots --out out/prior_scale/${x%%:*}/heldout
done
S=0.75
# ps20 LABEL METHOD: the real photos over 20 subsets at S*, into out/prior_scale20/LABEL
ps20() {
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py \
    --out out/prior_scale20/$1 --method "$1=$2" --sets apple,fox --draws 20 \
    --extra --prior-scale $S
}
for x in $DEEP; do ps20 ${x%%:*} quacamfm:runs/${x#*:}; done
ps20 Old $old
for x in $DEEP; do
  OMP_NUM_THREADS=1 quacamfm eval --method ${x%%:*}=quacamfm:runs/${x#*:} \
    --data synthetic:data/synth_arc:seen --frames 10 --max-sequences 25 --prior-scale $S \
    --protocol posediffusion --no-plots --out out/prior_scale/${x%%:*}/v22test
done
OMP_NUM_THREADS=1 quacamfm eval --method Old=$old --data $H --frames 10 --max-sequences 100 \
  --prior-scale $S --protocol posediffusion --no-plots --out out/prior_scale/Old/heldout
# the two tests added after Deep24k's and Deep24kSeed1's held-out rows (prior_scale.md): real
# photos at S = 0 (three deeper runs and the embedded model), and Deep8L24kSeed1 at S = 0

for x in $DEEP; do
  OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py \
    --out out/prior_scale0_20/${x%%:*} --method "${x%%:*}=quacamfm:runs/${x#*:}" \
    --sets apple,fox --draws 20 --extra --prior-scale 0
done
OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py --out out/prior_scale0_20/Old \
  --method "Old=$old" --sets apple,fox --draws 20 --extra --prior-scale 0
OMP_NUM_THREADS=1 quacamfm eval --method Deep8L24kSeed1=$R8 --data $H --frames 10 \
  --max-sequences 100 --prior-scale 0 --protocol posediffusion --no-plots \
  --out out/prior_scale0/Deep8L24kSeed1/heldout
# the pairings and reports of prior_scale.md
P=benchmarks/generalisation_paired.py
D=docs/generalisation/prior_scale
mkdir -p $D
{
  echo "## Held-out style: S* = 0.75 against S = 1 (the check), and the sweep's S = 1 rows against the earlier evaluation (a consistency check: identical)"
  for x in Deep24k Deep24kSeed1 Deep8L24k; do
    python $P out/prior_scale/$x out/gen_x/$x --sets heldout --label-a "$x [prior_scale=0.75]"
  done
  for x in Deep24k Deep24kSeed1 Deep8L24k; do
    python $P out/prior_scale/$x out/gen_x/$x --sets heldout --label-a "$x [prior_scale=1.0]"
  done
  echo; echo "## Held-out style: S = 0 against S = 1 (exploratory for these three runs)"
  for x in Deep24k Deep24kSeed1 Deep8L24k; do
    python $P out/prior_scale/$x out/gen_x/$x --sets heldout --label-a "$x [prior_scale=0.0]"
  done
  echo; echo "## The embedded model at S* = 0.75, held-out style"
  python $P out/prior_scale/Old out/gen_agg/old1 --sets heldout
  echo; echo "## v2.2 test split at S* = 0.75 against S = 1"
  for x in Deep24k Deep24kSeed1 Deep8L24k; do
    python $P out/prior_scale/$x out/gen_x/$x --sets v22test
  done
  echo; echo "## Real photos over 20 subsets, S* = 0.75 against S = 1"
  for x in Deep24k Deep24kSeed1 Deep8L24k Old; do
    python $P out/prior_scale20/$x out/gen_x20/$x --subsets apple,fox
  done
  echo; echo "## Real photos over 20 subsets, S = 0 against S = 1 (the test added after the held-out rows)"
  for x in Deep24k Deep24kSeed1 Deep8L24k Old; do
    python $P out/prior_scale0_20/$x out/gen_x20/$x --subsets apple,fox
  done
  if [ -f out/prior_scale0/Deep8L24kSeed1/heldout/metrics.json ]; then
    echo; echo "## Deep8L24kSeed1 (new model): S = 0 against S = 1, held-out style (the other added test)"
    python $P out/prior_scale0/Deep8L24kSeed1 out/gen_x/Deep8L24kSeed1 --sets heldout
  fi
} > $D/paired.md 2>&1
for x in Deep24k Deep24kSeed1 Deep8L24k Old; do
  cp out/prior_scale/$x/heldout/tables.md $D/heldout_$x.md
done
for x in Deep24k Deep24kSeed1 Deep8L24k; do cp out/prior_scale/$x/v22test/tables.md $D/v22test_$x.md; done
PYTHONPATH=src python benchmarks/generalisation.py report out/prior_scale20/{Deep24k,Deep24kSeed1,Deep8L24k,Old} --out $D/draws20_s075
PYTHONPATH=src python benchmarks/generalisation.py report out/prior_scale0_20/{Deep24k,Deep24kSeed1,Deep8L24k,Old} --out $D/draws20_s0
# per-item RRA@15 at S = 0 and 1 (added after all results, prior_scale.md; descriptive): the
# held-out style scored again, now with each item's RRA@15 in the samples
for x in $DEEP Deep8L24kSeed1:v22_arc_mirror24k_deep8_seed1; do
  OMP_NUM_THREADS=1 quacamfm eval --method ${x%%:*}=quacamfm:runs/${x#*:} --data $H --frames 10 \
    --max-sequences 100 --sweep prior_scale=0,1 --protocol posediffusion --no-plots \
    --out out/prior_scale_items/${x%%:*}/heldout
done
OMP_NUM_THREADS=2 quacamfm eval --method Old=$old --data $H --frames 10 --max-sequences 100 \
  --sweep prior_scale=0,1 --protocol posediffusion --no-plots --out out/prior_scale_items/Old/heldout
{
  for x in Deep24k Deep24kSeed1 Deep8L24k Deep8L24kSeed1 Old; do
    f=out/prior_scale_items/$x
    python $P $f $f --sets heldout --label-a "$x [prior_scale=0.0]" --label-b "$x [prior_scale=1.0]"
    echo
  done
} > docs/generalisation/prior_scale/paired_items.md
# 24. a second draw of the held-out style (docs/generalisation/fresh_heldout.md, rules fixed
#     before any result): 200 new sequences, every v2.2 run and the embedded model at S = 0 and
#     1 (two streams side by side, one thread each, from a snapshot of src), TM12 of Deep24k
quacamfm synth data/synth_proc_s1 --preset proc --seed 1 --workers 2 \
  --categories heldout_object --num-sequences 200
H2=synthetic:data/synth_proc_s1:unseen
fresh() {
  local x
  for x in "$@"; do
    OMP_NUM_THREADS=1 quacamfm eval --method "${x%%:*}=${x#*:}" --data $H2 --frames 10 \
      --max-sequences 200 --sweep prior_scale=0,1 --protocol posediffusion --no-plots \
      --out out/fresh/${x%%:*}/heldout2
  done
}
fresh Old:$old Deep24k:quacamfm:runs/v22_arc_mirror24k_deep \
  Deep24kSeed1:quacamfm:runs/v22_arc_mirror24k_deep_seed1 \
  Deep8L24k:quacamfm:runs/v22_arc_mirror24k_deep8 \
  Deep8L24kSeed1:quacamfm:runs/v22_arc_mirror24k_deep8_seed1 &
fresh MirrorArc24k:quacamfm:runs/v22_arc_mirror24k \
  MirrorArc24kSeed1:quacamfm:runs/v22_arc_mirror24k_seed1 \
  MirrorArc48k:quacamfm:runs/v22_arc_mirror48k &
wait
r=quacamfm:runs/v22_arc_mirror24k_deep
OMP_NUM_THREADS=1 quacamfm eval "--method=TM12Deep24k=consensus:ensemble:$r+mirrored:$r" \
  --data $H2 --frames 10 --max-sequences 200 --protocol posediffusion --no-plots \
  --hypotheses 12 --out out/fresh/TM12Deep24k/heldout2
D=docs/generalisation/fresh_heldout
mkdir -p $D
sweep_pair() {  # RUN_FOLDER LABEL: S = 0 against S = 1 of one sweep
  python $P out/fresh/$1 out/fresh/$1 --sets heldout2 --label-a "$2 [prior_scale=0.0]" \
    --label-b "$2 [prior_scale=1.0]"
}
run_pair() {  # A B: A against B at S = 1
  python $P out/fresh/$1 out/fresh/$2 --sets heldout2 --label-a "$1 [prior_scale=1.0]" \
    --label-b "$2 [prior_scale=1.0]"
}
{
  echo "## Rules 1 and 2: S = 0 against S = 1"
  for x in Deep24k Deep24kSeed1 Deep8L24k Deep8L24kSeed1 Old MirrorArc24k MirrorArc24kSeed1 \
    MirrorArc48k; do echo; echo "### $x"; sweep_pair $x $x; done
  echo; echo "## Rule 3: each deeper run against the 4-layer run of its seed, S = 1"
  for pr in Deep24k:MirrorArc24k Deep8L24k:MirrorArc24k Deep24kSeed1:MirrorArc24kSeed1 \
    Deep8L24kSeed1:MirrorArc24kSeed1; do
    echo; echo "### ${pr%%:*} against ${pr#*:}"; run_pair ${pr%%:*} ${pr#*:}
  done
  echo; echo "## Reported: MirrorArc48k against MirrorArc24k, every run against the embedded model"
  for pr in MirrorArc48k:MirrorArc24k Deep24k:Old Deep24kSeed1:Old Deep8L24k:Old \
    Deep8L24kSeed1:Old MirrorArc24k:Old MirrorArc24kSeed1:Old MirrorArc48k:Old; do
    echo; echo "### ${pr%%:*} against ${pr#*:}"; run_pair ${pr%%:*} ${pr#*:}
  done
  echo; echo "## Reported: TM12Deep24k against Deep24k's first hypothesis at S = 1 and at S = 0"
  for s in 1.0 0.0; do
    echo; python $P out/fresh/TM12Deep24k out/fresh/Deep24k --sets heldout2 \
      --label-b "Deep24k [prior_scale=$s]" --any-hypotheses
  done
} > $D/paired.md
for x in Old Deep24k Deep24kSeed1 Deep8L24k Deep8L24kSeed1 MirrorArc24k MirrorArc24kSeed1 \
  MirrorArc48k TM12Deep24k; do
  cp out/fresh/$x/heldout2/tables.md $D/heldout2_$x.md
done
# the paper's claims on the new draw (fresh_heldout.md, added after the rules above; its rule
# fixed before this evaluation): claims_v22.md's four runs, the flows at S = 0 and 1
OMP_NUM_THREADS=1 quacamfm eval --method QuacamFM=quacamfm:runs/c22_quacamfm \
  --method QuacamFM-lerp=quacamfm-lerp:runs/c22_lerp --method Diffusion=diffusion:runs/c22_diffusion \
  --method PoseReg=posereg:runs/c22_posereg --data $H2 --frames 10 --max-sequences 200 \
  --sweep prior_scale=0,1 --protocol posediffusion --no-plots --out out/fresh/Claims22/heldout2
cp out/fresh/Claims22/heldout2/tables.md $D/heldout2_Claims22.md
{
  echo "## The paper's claims on the new draw (claims_v22.md's runs), item by item"
  for pr in "QuacamFM [prior_scale=1.0]|QuacamFM-lerp [prior_scale=1.0]" \
    "QuacamFM [prior_scale=1.0]|Diffusion" \
    "QuacamFM [prior_scale=0.0]|QuacamFM-lerp [prior_scale=0.0]" \
    "QuacamFM [prior_scale=0.0]|Diffusion" "PoseReg|QuacamFM [prior_scale=1.0]" \
    "PoseReg|QuacamFM [prior_scale=0.0]" "QuacamFM [prior_scale=0.0]|QuacamFM [prior_scale=1.0]" \
    "QuacamFM-lerp [prior_scale=0.0]|QuacamFM-lerp [prior_scale=1.0]"; do
    echo; echo "### ${pr%%|*} against ${pr#*|}"
    python $P out/fresh/Claims22 out/fresh/Claims22 --sets heldout2 --label-a "${pr%%|*}" \
      --label-b "${pr#*|}"
  done
} > $D/paired_claims.md
# 25. six layers at a third seed with its own 4-layer control (docs/generalisation/depth_seed2.md,
#     the check fixed before either run started), one thread each, side by side, from a
#     snapshot of src; then each run's evaluations (the second held-out draw and the first at
#     S = 0 and 1, the first draw through generalisation.py, 20 real subsets, v2.2 test)
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 24000 --set model.num_layers=6 --seed 2 \
  --out runs/v22_arc_mirror24k_deep_seed2 &
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 24000 --seed 2 --out runs/v22_arc_mirror24k_seed2 &
wait
ev2() {
  local label=$1 run=$2 s
  fresh $label:$run
  OMP_NUM_THREADS=1 quacamfm eval --method "$label=$run" --data $H --frames 10 \
    --max-sequences 100 --sweep prior_scale=0,1 --protocol posediffusion --no-plots \
    --out out/prior_scale_items/$label/heldout
  evm $label $run
}
ev2 Deep24kSeed2 quacamfm:runs/v22_arc_mirror24k_deep_seed2 &
ev2 MirrorArc24kSeed2 quacamfm:runs/v22_arc_mirror24k_seed2 &
wait
D=docs/generalisation/depth_seed2
mkdir -p $D
{
  echo "## The check: Deep24kSeed2 against MirrorArc24kSeed2, second draw, S = 1"
  run_pair Deep24kSeed2 MirrorArc24kSeed2
  echo; echo "## First draw, S = 1"
  python $P out/prior_scale_items/Deep24kSeed2 out/prior_scale_items/MirrorArc24kSeed2 \
    --sets heldout --label-a "Deep24kSeed2 [prior_scale=1.0]" \
    --label-b "MirrorArc24kSeed2 [prior_scale=1.0]"
  for x in Deep24kSeed2 MirrorArc24kSeed2; do
    echo; echo "## $x: S = 0 against S = 1, second draw"; sweep_pair $x $x
    echo; echo "## $x: S = 0 against S = 1, first draw"
    python $P out/prior_scale_items/$x out/prior_scale_items/$x --sets heldout \
      --label-a "$x [prior_scale=0.0]" --label-b "$x [prior_scale=1.0]"
    echo; echo "## $x against the embedded model, second draw, S = 1"; run_pair $x Old
  done
  echo; echo "## Real photos, 20 subsets: Deep24kSeed2 against MirrorArc24kSeed2, and each against the embedded model"
  python $P out/gen_x20/Deep24kSeed2 out/gen_x20/MirrorArc24kSeed2 --subsets apple,fox
  for x in Deep24kSeed2 MirrorArc24kSeed2; do python $P out/gen_x20/$x out/gen_x20/Old --subsets apple,fox; done
  echo; echo "## v2.2 test split, S = 1"
  python $P out/gen_x/Deep24kSeed2 out/gen_x/MirrorArc24kSeed2 --sets v22test
} > $D/paired.md
for x in Deep24kSeed2 MirrorArc24kSeed2; do
  cp out/fresh/$x/heldout2/tables.md $D/heldout2_$x.md
  cp out/prior_scale_items/$x/heldout/tables.md $D/heldout_$x.md
done
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/Deep24kSeed2 \
  out/gen_x/MirrorArc24kSeed2 --out $D/synthetic
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x20/Deep24kSeed2 \
  out/gen_x20/MirrorArc24kSeed2 out/gen_x20/Old --out $D/draws20
# 26. TM at smaller prior scales (docs/generalisation/prior_scale_k.md, rule fixed before any
#     result): selection on the first held-out draw, the test on the second
tmk() {  # DATA MAXSEQ OUTROOT "SCALES" "LABEL:RUN ..."
  local x s label r
  for x in $5; do
    label=${x%%:*}; r=quacamfm:runs/${x#*:}
    for s in $4; do
      OMP_NUM_THREADS=1 quacamfm eval "--method=TM$label=consensus:ensemble:$r+mirrored:$r" \
        --data $1 --frames 10 --max-sequences $2 --protocol posediffusion --no-plots \
        --hypotheses 6 --prior-scale $s --out $3/TM$label/s$s
    done
  done
}
TMK="Deep24k:v22_arc_mirror24k_deep Deep24kSeed1:v22_arc_mirror24k_deep_seed1"
tmk $H 100 out/tmk1 "0 0.25 0.5 1" "$TMK"
tmk $H2 200 out/tmk2 "0.25 1" "$TMK"
D=docs/generalisation/prior_scale_k
mkdir -p $D
for x in Deep24k Deep24kSeed1; do
  for s in 0 0.25 0.5 1; do cp out/tmk1/TM$x/s$s/tables.md $D/first_TM${x}_s$s.md; done
  for s in 0.25 1; do
    cp out/tmk2/TM$x/s$s/tables.md $D/second_TM${x}_s$s.md
    mkdir -p out/tmk2/TM${x}_S$s; ln -sfn ../TM$x/s$s out/tmk2/TM${x}_S$s/heldout2
  done
done
{
  for x in Deep24k Deep24kSeed1; do
    echo "## TM$x: S = 0.25 against S = 1 (the test)"
    python $P out/tmk2/TM${x}_S0.25 out/tmk2/TM${x}_S1 --sets heldout2
    echo; echo "## TM$x at S = 0.25 against $x's single draw at S = 0"
    python $P out/tmk2/TM${x}_S0.25 out/fresh/$x --sets heldout2 \
      --label-b "$x [prior_scale=0.0]" --any-hypotheses
    echo
  done
} > $D/paired.md
for x in Deep24k Deep24kSeed1; do
  echo "## TM$x at S = 1 against $x's single draw at S = 0"
  python $P out/tmk2/TM${x}_S1 out/fresh/$x --sets heldout2 --label-b "$x [prior_scale=0.0]" \
    --any-hypotheses
  echo
done >> $D/paired.md
# 27. the 48,000-step recipe at seeds 1 and 2 (docs/generalisation/budget48k_seeds.md, checks
#     fixed before either run ended), one thread each, side by side, from a snapshot of src;
#     each run then gets ev2's evaluations and its memorisation; MirrorArc48k and
#     MirrorArc24kSeed1 at S = 0 on the first draw (cells left empty before)
for s in 1 2; do
  OMP_NUM_THREADS=1 quacamfm train $M24 --steps 48000 --seed $s \
    --out runs/v22_arc_mirror48k_seed$s &
done
for x in MirrorArc48k:v22_arc_mirror48k MirrorArc24kSeed1:v22_arc_mirror24k_seed1; do
  OMP_NUM_THREADS=1 quacamfm eval --method "${x%%:*}=quacamfm:runs/${x#*:}" --data $H \
    --frames 10 --max-sequences 100 --sweep prior_scale=0,1 --protocol posediffusion \
    --no-plots --out out/prior_scale_items/${x%%:*}/heldout
done
wait
for s in 1 2; do
  (ev2 MirrorArc48kSeed$s quacamfm:runs/v22_arc_mirror48k_seed$s
   memo MirrorArc48kSeed$s v22_arc_mirror48k_seed$s) &
done
wait
D=docs/generalisation/budget48k_seeds
mkdir -p $D
{
  for s in 1 2; do
    a=MirrorArc48kSeed$s b=MirrorArc24kSeed$s
    echo "## The check at seed $s: $a against $b, second draw, S = 1"; run_pair $a $b
    echo; echo "## Seed $s, first draw, S = 1"
    python $P out/prior_scale_items/$a out/prior_scale_items/$b --sets heldout \
      --label-a "$a [prior_scale=1.0]" --label-b "$b [prior_scale=1.0]"
    echo; echo "## Seed $s, second draw, S = 0"
    python $P out/fresh/$a out/fresh/$b --sets heldout2 --label-a "$a [prior_scale=0.0]" \
      --label-b "$b [prior_scale=0.0]"
    echo; echo "## $a: S = 0 against S = 1, second draw"; sweep_pair $a $a
    echo; echo "## $a: S = 0 against S = 1, first draw"
    python $P out/prior_scale_items/$a out/prior_scale_items/$a --sets heldout \
      --label-a "$a [prior_scale=0.0]" --label-b "$a [prior_scale=1.0]"
    echo; echo "## $a against the embedded model, second draw, S = 1"; run_pair $a Old
    echo; echo "## Seed $s, real photos, 20 subsets: $a against $b, and against the embedded model"
    python $P out/gen_x20/$a out/gen_x20/$b --subsets apple,fox
    python $P out/gen_x20/$a out/gen_x20/Old --subsets apple,fox
    echo; echo "## Seed $s, v2.2 test split, S = 1"
    python $P out/gen_x/$a out/gen_x/$b --sets v22test
    echo
  done
  echo "## MirrorArc48k: S = 0 against S = 1, first draw"
  python $P out/prior_scale_items/MirrorArc48k out/prior_scale_items/MirrorArc48k --sets heldout \
    --label-a "MirrorArc48k [prior_scale=0.0]" --label-b "MirrorArc48k [prior_scale=1.0]"
} > $D/paired.md
for s in 1 2; do
  x=MirrorArc48kSeed$s
  cp out/fresh/$x/heldout2/tables.md $D/heldout2_$x.md
  cp out/prior_scale_items/$x/heldout/tables.md $D/heldout_$x.md
  cp out/gen_x/$x/train_eval.txt $D/train_eval_$x.txt
  cp runs/v22_arc_mirror48k_seed$s/config.json $D/v22_arc_mirror48k_seed${s}_config.json
  cp runs/v22_arc_mirror48k_seed$s/metrics.csv $D/v22_arc_mirror48k_seed${s}_metrics.csv
done
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x/MirrorArc48kSeed1 \
  out/gen_x/MirrorArc48kSeed2 --out $D/synthetic
PYTHONPATH=src python benchmarks/generalisation.py report out/gen_x20/MirrorArc48kSeed1 \
  out/gen_x20/MirrorArc48kSeed2 out/gen_x20/Old --out $D/draws20
# the standing table of the README and docs/generalisation/README.md
python benchmarks/generalisation_standing.py --run Old --run MirrorArc24k --run MirrorArc24kSeed1 \
  --run MirrorArc24kSeed2 --run MirrorArc48k --run MirrorArc48kSeed1 --run MirrorArc48kSeed2 \
  --run Deep24k --run Deep24kSeed1 --run Deep24kSeed2 --run Deep8L24k --run Deep8L24kSeed1 \
  --recipe MirrorArc24k=MirrorArc24k,MirrorArc24kSeed1,MirrorArc24kSeed2 \
  --recipe MirrorArc48k=MirrorArc48k,MirrorArc48kSeed1,MirrorArc48kSeed2 \
  --recipe Deep24k=Deep24k,Deep24kSeed1,Deep24kSeed2 > docs/generalisation/standing.md
# reported, no rule (budget48k_seeds.md, "TM of the recipe"): TM (6 hypotheses, 3 on the mirror
# images) of the three seeds on the second draw and of the new seeds on the first
tm48() {  # LABEL RUN DATA MAXSEQ SET
  OMP_NUM_THREADS=1 quacamfm eval "--method=TM$1=consensus:ensemble:quacamfm:runs/$2+mirrored:quacamfm:runs/$2" \
    --data $3 --frames 10 --max-sequences $4 --protocol posediffusion --no-plots \
    --hypotheses 6 --out out/tm48s/TM$1/$5
}
(tm48 MirrorArc48kSeed1 v22_arc_mirror48k_seed1 $H2 200 heldout2
 tm48 MirrorArc48kSeed2 v22_arc_mirror48k_seed2 $H 100 heldout
 tm48 MirrorArc48k v22_arc_mirror48k $H2 200 heldout2) &
(tm48 MirrorArc48kSeed2 v22_arc_mirror48k_seed2 $H2 200 heldout2
 tm48 MirrorArc48kSeed1 v22_arc_mirror48k_seed1 $H 100 heldout) &
wait
{
  for x in MirrorArc48k MirrorArc48kSeed1 MirrorArc48kSeed2; do
    echo "## TM$x against $x's first hypothesis, second draw, S = 1"
    python $P out/tm48s/TM$x out/fresh/$x --sets heldout2 --label-b "$x [prior_scale=1.0]" \
      --any-hypotheses
    echo
  done
  for x in MirrorArc48kSeed1 MirrorArc48kSeed2; do
    echo "## TM$x against $x's first hypothesis, first draw, S = 1"
    python $P out/tm48s/TM$x out/prior_scale_items/$x --sets heldout --label-b "$x [prior_scale=1.0]" \
      --any-hypotheses
    echo
  done
} > docs/generalisation/budget48k_seeds/paired_tm.md
# TM of the new seeds on the real photos, 20 subsets (reported, no rule)
mkdir -p docs/generalisation/budget48k_seeds/draws20_tm
for s in 1 2; do  # g20 (section 16): 20 real subsets, ${HYP:-6} hypotheses
  r=quacamfm:runs/v22_arc_mirror48k_seed$s
  g20 out/gen_tm48s_20/TMMirrorArc48kSeed$s "TMMirrorArc48kSeed$s=consensus:ensemble:$r+mirrored:$r" &
done
wait
for s in 1 2; do
  echo "## TMMirrorArc48kSeed$s against MirrorArc48kSeed$s's first hypothesis, real photos, 20 subsets"
  python $P out/gen_tm48s_20/TMMirrorArc48kSeed$s out/gen_x20/MirrorArc48kSeed$s \
    --subsets apple,fox --any-hypotheses
  echo
  cp out/gen_tm48s_20/TMMirrorArc48kSeed$s/summary.md \
    docs/generalisation/budget48k_seeds/draws20_tm/summary_TMMirrorArc48kSeed$s.md
done >> docs/generalisation/budget48k_seeds/paired_tm.md

# 28. a third, unread draw of the held-out style (docs/generalisation/third_draw.md, rules fixed
#     before the draw was generated): nothing trained; ten runs' first hypotheses at S = 0 and
#     1, TM (6 hypotheses) and TM12 of the three 48,000-step seeds, S = 1
quacamfm synth data/synth_proc_s2 --preset proc --seed 2 --workers 2 \
  --categories heldout_object --num-sequences 200
H3=synthetic:data/synth_proc_s2:unseen
third() {  # LABEL SPEC: first hypothesis at S = 0 and 1
  OMP_NUM_THREADS=1 quacamfm eval --method "$1=$2" --data $H3 --frames 10 --max-sequences 200 \
    --sweep prior_scale=0,1 --protocol posediffusion --no-plots --out out/third/$1/heldout3
}
third_tm() {  # K PREFIX LABEL RUN: the consensus of K hypotheses, half on the mirror images
  local r=quacamfm:runs/$4
  OMP_NUM_THREADS=1 quacamfm eval "--method=$2$3=consensus:ensemble:$r+mirrored:$r" --data $H3 \
    --frames 10 --max-sequences 200 --protocol posediffusion --no-plots --hypotheses $1 \
    --out out/third/$2$3/heldout3
}
(third Old $old
 for x in MirrorArc24k:v22_arc_mirror24k MirrorArc24kSeed1:v22_arc_mirror24k_seed1 \
     MirrorArc24kSeed2:v22_arc_mirror24k_seed2 Deep24k:v22_arc_mirror24k_deep; do
   third ${x%%:*} quacamfm:runs/${x#*:}
 done
 for x in MirrorArc48k:v22_arc_mirror48k MirrorArc48kSeed1:v22_arc_mirror48k_seed1 \
     MirrorArc48kSeed2:v22_arc_mirror48k_seed2; do
   third_tm 6 TM ${x%%:*} ${x#*:}
 done
 third_tm 12 TM12 MirrorArc48kSeed2 v22_arc_mirror48k_seed2) &
(for x in MirrorArc48k:v22_arc_mirror48k MirrorArc48kSeed1:v22_arc_mirror48k_seed1 \
     MirrorArc48kSeed2:v22_arc_mirror48k_seed2 Deep24kSeed1:v22_arc_mirror24k_deep_seed1 \
     Deep24kSeed2:v22_arc_mirror24k_deep_seed2; do
   third ${x%%:*} quacamfm:runs/${x#*:}
 done
 third_tm 12 TM12 MirrorArc48k v22_arc_mirror48k
 third_tm 12 TM12 MirrorArc48kSeed1 v22_arc_mirror48k_seed1) &
wait

# 29. MirrorArc48k retrained on a fresh machine and scored on the third draw, with TM and TM12
#     (docs/generalisation/third_draw.md, last section; plan fixed before training ended):
#     section 15's data, section 18's command (two threads; stopped at step 2,068 and continued
#     with --resume on one thread), section 28's evaluations
quacamfm synth data/synth_arc --preset proc_arc --seed 1 --workers 2
OMP_NUM_THREADS=2 quacamfm train $M24 --steps 48000 --out runs/v22_arc_mirror48k
r=quacamfm:runs/v22_arc_mirror48k
third MirrorArc48kRe $r
third_tm 6 TM MirrorArc48kRe v22_arc_mirror48k
third_tm 12 TM12 MirrorArc48kRe v22_arc_mirror48k
P=benchmarks/generalisation_paired.py
D=docs/generalisation/third_draw
for p in TM TM12; do
  python $P out/third/${p}MirrorArc48kRe out/third/MirrorArc48kRe --sets heldout3 \
    --label-b "MirrorArc48kRe [prior_scale=1.0]" --any-hypotheses; echo
done > $D/paired_retrain.md
python $P out/third/MirrorArc48kRe out/third/MirrorArc48kRe --sets heldout3 \
  --label-a "MirrorArc48kRe [prior_scale=0.0]" --label-b "MirrorArc48kRe [prior_scale=1.0]" \
  > $D/paired_retrain_s0_s1.md
python $P out/third/TM12MirrorArc48kRe out/third/TMMirrorArc48kRe --sets heldout3 \
  --any-hypotheses > $D/paired_retrain_tm12_tm.md
python $P out/third/MirrorArc48kRe out/third/Old --sets heldout3 \
  --label-a "MirrorArc48kRe [prior_scale=1.0]" --label-b "Old [prior_scale=1.0]" \
  > $D/paired_retrain_old.md
for x in MirrorArc48kRe TMMirrorArc48kRe TM12MirrorArc48kRe; do
  cp out/third/$x/heldout3/tables.md $D/heldout3_$x.md
done
# the retrain on the real photos, 20 subsets of 10 (the protocol's figure: subsets 0-4)
OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py \
  --out out/gen_x20/MirrorArc48kRe --method "MirrorArc48kRe=$r" --sets apple,fox --draws 20
# the embedded model's TM on the third draw (reported as it fell, no rule), against its first
# hypothesis at S = 1 (third Old, section 28)
OMP_NUM_THREADS=1 quacamfm eval "--method=TMOld=consensus:ensemble:$old+mirrored:$old" --data $H3 \
  --frames 10 --max-sequences 200 --protocol posediffusion --no-plots --hypotheses 6 \
  --out out/third/TMOld/heldout3
cp out/third/TMOld/heldout3/tables.md docs/generalisation/third_draw/heldout3_TMOld.md
python $P out/third/TMOld out/third/Old --sets heldout3 --label-b "Old [prior_scale=1.0]" \
  --any-hypotheses > docs/generalisation/third_draw/paired_TMOld_Old.md
OMP_NUM_THREADS=2 quacamfm eval --method MirrorArc48kRe=$r --data synthetic:data/synth_arc:seen \
  --frames 10 --max-sequences 25 --protocol posediffusion --no-plots \
  --out out/gen_x/MirrorArc48kRe/v22test
cp out/gen_x/MirrorArc48kRe/v22test/tables.md docs/generalisation/third_draw/v22test_MirrorArc48kRe.md
g20 out/gen_tm_re20 TMMirrorArc48kRe=consensus:ensemble:$r+mirrored:$r  # section 16, 6 hypotheses
cp out/gen_tm_re20/summary.md docs/generalisation/third_draw/real20_TMMirrorArc48kRe.md
python $P out/gen_tm_re20 out/gen_x20/MirrorArc48kRe --subsets apple,fox --any-hypotheses \
  > docs/generalisation/third_draw/paired_real20_TM_retrain.md

# 30. depth against steps at equal training time, and a second reference frame at test time
#     (docs/generalisation/fourth_draw.md, rules fixed before any result): a fourth, unread
#     draw of the held-out style; Deep32k (6 layers, 32,000 steps: MirrorArc48k's training
#     time) from section 29's data; TMR12, 12 hypotheses, 3 from each of the flow, the flow on
#     the mirror images, the flow with frame N // 2 as the reference, and both
quacamfm synth data/synth_proc_s3 --preset proc --seed 3 --workers 1 \
  --categories heldout_object --num-sequences 200
H4=synthetic:data/synth_proc_s3:unseen
OMP_NUM_THREADS=1 quacamfm train $M24 --steps 32000 --set model.num_layers=6 \
  --out runs/v22_arc_mirror32k_deep
fourth() {  # LABEL SPEC: first hypothesis at S = 0 and 1
  OMP_NUM_THREADS=1 quacamfm eval --method "$1=$2" --data $H4 --frames 10 --max-sequences 200 \
    --sweep prior_scale=0,1 --protocol posediffusion --no-plots --out out/fourth/$1/heldout4
}
tm_of() { echo "consensus:ensemble:$1+mirrored:$1"; }  # SPEC: TM's views of a method
tmr_of() {  # SPEC: TMR's four views of a method
  echo "consensus:ensemble:$1+mirrored:$1+rereferenced:$1+mirrored:rereferenced:$1"
}
kdraw() {  # K LABEL SPEC DRAW (3 or 4): the first of K hypotheses (a consensus) on a draw
  local data=$H3 dir=third
  if [ "$4" = 4 ]; then data=$H4; dir=fourth; fi
  OMP_NUM_THREADS=1 quacamfm eval "--method=$2=$3" --data $data --frames 10 \
    --max-sequences 200 --protocol posediffusion --no-plots --hypotheses $1 \
    --out out/$dir/$2/heldout$4
}
r=quacamfm:runs/v22_arc_mirror48k
d=quacamfm:runs/v22_arc_mirror32k_deep
P=benchmarks/generalisation_paired.py
D=docs/generalisation/fourth_draw
pl() {  # DRAW (3 or 4) A LABEL_A B LABEL_B: two labelled methods of out/<draw>/, item by item
  local dir=third; if [ "$1" = 4 ]; then dir=fourth; fi
  python $P out/$dir/$2 out/$dir/$4 --sets heldout$1 --label-a "$3" --label-b "$5"
}
# B on the development draw (the third), then the test on the fourth
kdraw 12 TMR12MirrorArc48kRe "$(tmr_of $r)" 3
python $P out/third/TMR12MirrorArc48kRe out/third/TM12MirrorArc48kRe --sets heldout3 \
  > $D/paired_heldout3_TMR12_TM12.md
fourth MirrorArc48kRe $r
kdraw 12 TM12MirrorArc48kRe "$(tm_of $r)" 4
kdraw 12 TMR12MirrorArc48kRe "$(tmr_of $r)" 4
fourth Old $old
python $P out/fourth/TMR12MirrorArc48kRe out/fourth/TM12MirrorArc48kRe --sets heldout4 \
  > $D/paired_heldout4_TMR12_TM12.md
python $P out/fourth/TMR12MirrorArc48kRe out/fourth/MirrorArc48kRe --sets heldout4 \
  --label-b "MirrorArc48kRe [prior_scale=1.0]" --any-hypotheses > $D/paired_heldout4_TMR12_first.md
pl 4 MirrorArc48kRe "MirrorArc48kRe [prior_scale=0.0]" MirrorArc48kRe \
  "MirrorArc48kRe [prior_scale=1.0]" > $D/paired_heldout4_retrain_s0_s1.md
pl 4 MirrorArc48kRe "MirrorArc48kRe [prior_scale=1.0]" Old "Old [prior_scale=1.0]" \
  > $D/paired_heldout4_retrain_old.md
for x in MirrorArc48kRe TM12MirrorArc48kRe TMR12MirrorArc48kRe Old; do
  cp out/fourth/$x/heldout4/tables.md $D/heldout4_$x.md
done
cp out/third/TMR12MirrorArc48kRe/heldout3/tables.md $D/heldout3_TMR12MirrorArc48kRe.md
# the real photos, 20 subsets of 10, 12 hypotheses
HYP=12 g20 out/gen_tmr20/TM12MirrorArc48kRe TM12MirrorArc48kRe="$(tm_of $r)"
HYP=12 g20 out/gen_tmr20/TMR12MirrorArc48kRe TMR12MirrorArc48kRe="$(tmr_of $r)"
python $P out/gen_tmr20/TMR12MirrorArc48kRe out/gen_tmr20/TM12MirrorArc48kRe --subsets apple,fox \
  > $D/paired_real20_TMR12_TM12.md
python $P out/gen_tmr20/TMR12MirrorArc48kRe out/gen_x20/MirrorArc48kRe --subsets apple,fox \
  --any-hypotheses > $D/paired_real20_TMR12_first.md
for x in TM12MirrorArc48kRe TMR12MirrorArc48kRe; do
  cp out/gen_tmr20/$x/summary.md $D/real20_$x.md
done
# A: Deep32k on both draws, its TMR12, the real photos and the v2.2 test split
fourth Deep32k $d
third Deep32k $d
kdraw 12 TMR12Deep32k "$(tmr_of $d)" 4
OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/generalisation.py \
  --out out/gen_x20/Deep32k --method "Deep32k=$d" --sets apple,fox --draws 20
OMP_NUM_THREADS=1 quacamfm eval --method Deep32k=$d --data synthetic:data/synth_arc:seen \
  --frames 10 --max-sequences 25 --protocol posediffusion --no-plots \
  --out out/gen_x/Deep32k/v22test
cp out/gen_x20/Deep32k/summary.md $D/real20_Deep32k.md
cp out/gen_x/Deep32k/v22test/tables.md $D/v22test_Deep32k.md
for x in Deep32k TMR12Deep32k; do cp out/fourth/$x/heldout4/tables.md $D/heldout4_$x.md; done
cp out/third/Deep32k/heldout3/tables.md $D/heldout3_Deep32k.md
for s in 1.0 0.0; do
  pl 4 Deep32k "Deep32k [prior_scale=$s]" MirrorArc48kRe "MirrorArc48kRe [prior_scale=$s]" \
    > $D/paired_heldout4_deep32k_retrain$([ $s = 0.0 ] && echo _s0).md
done
pl 3 Deep32k "Deep32k [prior_scale=1.0]" MirrorArc48kRe "MirrorArc48kRe [prior_scale=1.0]" \
  > $D/paired_heldout3_deep32k_retrain.md
pl 4 Deep32k "Deep32k [prior_scale=0.0]" Deep32k "Deep32k [prior_scale=1.0]" \
  > $D/paired_heldout4_deep32k_s0_s1.md
python $P out/fourth/TMR12Deep32k out/fourth/TMR12MirrorArc48kRe --sets heldout4 \
  > $D/paired_heldout4_TMR12_deep32k_retrain.md
python $P out/gen_x20/Deep32k out/gen_x20/MirrorArc48kRe --subsets apple,fox \
  > $D/paired_real20_deep32k_retrain.md
# the embedded model's TM12 and TMR12 on the fourth draw (reported, no rule)
kdraw 12 TM12Old "$(tm_of $old)" 4
kdraw 12 TMR12Old "$(tmr_of $old)" 4
python $P out/fourth/TMR12Old out/fourth/TM12Old --sets heldout4 \
  > $D/paired_heldout4_TMR12Old_TM12Old.md
# six hypotheses: TM and TMR6 of the retrain on the fourth draw (reported, no rule)
kdraw 6 TMMirrorArc48kRe "$(tm_of $r)" 4
kdraw 6 TMR6MirrorArc48kRe "$(tmr_of $r)" 4
python $P out/fourth/TMR6MirrorArc48kRe out/fourth/TMMirrorArc48kRe --sets heldout4 \
  > $D/paired_heldout4_TMR6_TM.md
python $P out/fourth/TMR12MirrorArc48kRe out/fourth/TMR6MirrorArc48kRe --sets heldout4 \
  --any-hypotheses > $D/paired_heldout4_TMR12_TMR6.md
