#!/bin/bash
# Issue 29 item 1: the runs of REPORT.md. Same rollout data (walls-grid, 10k snapshots, 16 per world,
# seed 0) with trail_length=10 vs 0 (same states and labels), the communication comparison's
# recipe, CNN, seeds 0 1 2. Resumable: rerun it (a run with a last.pt resumes).
# Run from the repository root; DATA and RUNS default to ./data and ./runs/memory.
set -e
export OMP_NUM_THREADS=1
DATA=${DATA:-data}; R=${RUNS:-runs/memory}
[ -f $DATA/walls-grid-rollout-trail10/manifest.json ] || mrpp generate --dataset walls-grid \
  --snapshots 10000 --seed 0 --source rollout --snapshots-per-world 16 --env trail_length=10 \
  --out $DATA/walls-grid-rollout-trail10
[ -f $DATA/walls-grid-rollout/manifest.json ] || mrpp generate --dataset walls-grid \
  --snapshots 10000 --seed 0 --source rollout --snapshots-per-world 16 --out $DATA/walls-grid-rollout
RECIPE="--epochs 30 --iterations 100 --batch-size 16 --lr 1e-3 --amp off --channels-last on --threads 1 --augment d4 --option encoder_channels=[16,32,64]"
for seed in 0 1 2; do for arm in trail plain; do
  out=$R/cnn-$arm-s$seed
  [ -f $out/test_metrics.json ] && continue
  case $arm in trail) D=$DATA/walls-grid-rollout-trail10 ;; plain) D=$DATA/walls-grid-rollout ;; esac
  RES=; [ -f $out/last.pt ] && RES=--resume
  mrpp train --model cnn --data $D --out $out $RECIPE --seed $seed $RES
done; done
python benchmarks/memory_gain.py --trail-data $DATA/walls-grid-rollout-trail10 \
  --plain-data $DATA/walls-grid-rollout --trail $R/cnn-trail-s{0,1,2} --plain $R/cnn-plain-s{0,1,2} \
  --maps 200 --out results/memory
