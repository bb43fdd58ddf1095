#!/bin/bash
# The long CNN curve of REPORT.md (issue 28): walls-grid 40,000 snapshots, the comparison's recipe,
# 30 epochs x 500 = 15,000 steps (validation every 500: the 8,000-snapshot val split costs ~a
# minute), and the 2,500-snapshot data point at the comparison's 3,000 steps. Resumable: rerun it.
# Run from the repository root; DATA and RUNS default to ./data and ./runs/curves_long.
set -e
export OMP_NUM_THREADS=1
DATA=${DATA:-data}; R=${RUNS:-runs/curves_long}
RECIPE="--batch-size 16 --lr 1e-3 --amp off --channels-last on --threads 1 --augment d4 --option encoder_channels=[16,32,64]"
for n in 40000 2500; do
  [ -f $DATA/walls-grid-$n/manifest.json ] || mrpp generate --dataset walls-grid --snapshots $n --seed 0 --out $DATA/walls-grid-$n
done
run() {  # name data epochs iterations
  [ -f $R/$1/test_metrics.json ] && return 0
  RES=; [ -f $R/$1/last.pt ] && RES=--resume
  mrpp train --model cnn --data $2 --out $R/$1 --epochs $3 --iterations $4 $RECIPE --seed 0 $RES
}
run cnn-40k-s0 $DATA/walls-grid-40000 30 500
run cnn-2500-s0 $DATA/walls-grid-2500 30 100
python benchmarks/augment_curve.py cnn-40k-s0=$R/cnn-40k-s0 cnn-2500-s0=$R/cnn-2500-s0 --out results/communication/curves_long
python benchmarks/curve_extrapolation.py cnn-40k-long=$R/cnn-40k-s0 --target 0.75 --holdout 3000 \
  --predict 10000,15000 --out results/communication/curves_long
