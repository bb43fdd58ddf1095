#!/bin/bash
# interim look: seeds 0 and 1 of every walls-grid arm, the rules beside (from the repository root;
# runs/ and data/ as in ../run.sh, which makes the 3-seed table)
export OMP_NUM_THREADS=1
R=runs; D=data
arms() { echo "$1-s0,$1-s1"; }
python benchmarks/closed_loop_table.py --data $D/walls-grid-rollout --maps 200 --seed 0 \
  --arm expert=expert --arm greedy-safe=greedy-safe \
  --arm BC=$(arms $R/memory/cnn-plain) --arm "BC+trail=$(arms $R/memory/cnn-trail)" \
  --arm DAgger=$(arms $R/dagger29/plain) --arm "DAgger+trail=$(arms $R/dagger29/trail)" \
  --baseline BC --pair DAgger+trail:DAgger --pair DAgger+trail:BC+trail --out results/closed_loop/walls-grid-seeds01
