#!/bin/bash
# Issue 29 item 2: the runs and tables of REPORT.md. Resumable: rerun it (every BC run, DAgger run and
# episode cache resumes). Run from the repository root; DATA and RUNS default to ./data and ./runs.
# The walls BC runs are those of results/memory/run.sh (RUNS/memory).
set -e
export OMP_NUM_THREADS=1
DATA=${DATA:-data}; R=${RUNS:-runs}
RECIPE="--epochs 30 --iterations 100 --batch-size 16 --lr 1e-3 --amp off --channels-last on --threads 1 --augment d4 --option encoder_channels=[16,32,64]"
gen() {  # gen DATASET OUT [ENV...]
  [ -f $2/manifest.json ] || mrpp generate --dataset $1 --snapshots 10000 --seed 0 --source rollout \
    --snapshots-per-world 16 ${3:+--env $3} --out $2
}
gen walls-grid $DATA/walls-grid-rollout; gen walls-grid $DATA/walls-grid-rollout-trail10 trail_length=10
gen complex-random $DATA/complex-random-rollout; gen complex-random $DATA/complex-random-rollout-trail10 trail_length=10
# the obstacle memory (REPORT.md, rules 5-7): the same snapshots plus the memory array
gen walls-grid $DATA/walls-grid-rollout-memory2 memory_scale=2; gen complex-random $DATA/complex-random-rollout-memory2 memory_scale=2
bc() {  # bc DATA OUT SEED
  [ -f $2/test_metrics.json ] && return; RES=; [ -f $2/last.pt ] && RES=--resume
  mrpp train --model cnn --data $1 --out $2 $RECIPE --seed $3 $RES
}
dg() {  # dg DATA INIT OUT SEED [--step-control-of DRUN]
  python benchmarks/dagger_budget.py run --data $1 --init $2 --out $3 --seed $4 ${5:+--step-control-of $5}
}
for s in 0 1 2; do
  bc $DATA/walls-grid-rollout $R/memory/cnn-plain-s$s $s
  bc $DATA/walls-grid-rollout-trail10 $R/memory/cnn-trail-s$s $s
  dg $DATA/walls-grid-rollout $R/memory/cnn-plain-s$s $R/dagger29/plain-s$s $s
  dg $DATA/walls-grid-rollout-trail10 $R/memory/cnn-trail-s$s $R/dagger29/trail-s$s $s
  # the step control of DAgger + trail (REPORT.md, question 2): the same rounds on the expert data alone
  dg $DATA/walls-grid-rollout-trail10 $R/memory/cnn-trail-s$s $R/dagger29/sc-walls-trail-s$s $s $R/dagger29/trail-s$s
  bc $DATA/walls-grid-rollout-memory2 $R/memory/cnn-mem-s$s $s
  dg $DATA/walls-grid-rollout-memory2 $R/memory/cnn-mem-s$s $R/dagger29/mem-s$s $s
  for arm in plain trail mem; do
    D=$DATA/complex-random-rollout; [ $arm = trail ] && D=$D-trail10; [ $arm = mem ] && D=$D-memory2
    bc $D $R/dagger29/bc-complex-$arm-s$s $s
    dg $D $R/dagger29/bc-complex-$arm-s$s $R/dagger29/dg-complex-$arm-s$s $s
  done
done
arms() {  # arms PREFIX-OF-RUN... -> comma list of seeds 0,1,2
  echo "$1-s0,$1-s1,$1-s2"
}
python benchmarks/closed_loop_table.py --data $DATA/walls-grid-rollout --maps 200 --seed 0 \
  --arm expert=expert --arm greedy-safe=greedy-safe \
  --arm expert-own=expert-own --arm expert-own-memory=expert-own-memory \
  --arm expert-1-hop=expert-1-hop --arm expert-1-hop-memory=expert-1-hop-memory \
  --arm BC=$(arms $R/memory/cnn-plain) --arm "BC+trail=$(arms $R/memory/cnn-trail)" \
  --arm DAgger=$(arms $R/dagger29/plain) --arm "DAgger+trail=$(arms $R/dagger29/trail)" \
  --arm "BC+trail continued=$(arms $R/dagger29/sc-walls-trail)" \
  --arm "BC+obstacle memory=$(arms $R/memory/cnn-mem)" --arm "DAgger+obstacle memory=$(arms $R/dagger29/mem)" \
  --baseline BC --pair "DAgger+obstacle memory:DAgger" --pair "BC+obstacle memory:BC" \
  --pair "DAgger+obstacle memory:DAgger+trail" --pair "expert-own-memory:DAgger+obstacle memory" \
  --pair DAgger+trail:DAgger --pair DAgger+trail:BC+trail \
  --pair "DAgger+trail:BC+trail continued" --pair "BC+trail continued:BC+trail" \
  --pair expert-own:DAgger+trail --pair expert-own-memory:expert-own --pair expert-1-hop:expert-own \
  --out results/closed_loop/walls-grid
python benchmarks/closed_loop_table.py --data $DATA/complex-random-rollout --maps 200 --seed 0 \
  --arm expert=expert --arm greedy-safe=greedy-safe \
  --arm expert-own=expert-own --arm expert-own-memory=expert-own-memory \
  --arm BC=$(arms $R/dagger29/bc-complex-plain) --arm DAgger=$(arms $R/dagger29/dg-complex-plain) \
  --arm "BC+trail=$(arms $R/dagger29/bc-complex-trail)" --arm "DAgger+trail=$(arms $R/dagger29/dg-complex-trail)" \
  --arm "BC+obstacle memory=$(arms $R/dagger29/bc-complex-mem)" --arm "DAgger+obstacle memory=$(arms $R/dagger29/dg-complex-mem)" \
  --pair "DAgger+obstacle memory:DAgger" --pair "BC+obstacle memory:BC" --pair "expert-own-memory:DAgger+obstacle memory" \
  --baseline BC --pair DAgger+trail:DAgger --pair DAgger+trail:BC+trail --pair expert-own:DAgger \
  --out results/closed_loop/complex-random
