#!/bin/bash
# early look: seed 0 of every walls arm, the rules beside (the caches are the final table's)
export OMP_NUM_THREADS=1  # from the repository root; runs/ and data/ as in ../run.sh
python benchmarks/closed_loop_table.py --data data/walls-grid-rollout --maps 200 --seed 0 \
  --arm BC=runs/memory/cnn-plain-s0 --arm BC+trail=runs/memory/cnn-trail-s0 \
  --arm DAgger=runs/dagger29/plain-s0 --arm DAgger+trail=runs/dagger29/trail-s0 \
  --arm expert=expert --arm greedy-safe=greedy-safe \
  --baseline BC --pair DAgger+trail:DAgger --out results/closed_loop/walls-grid-seed0
