#!/bin/bash
# A/B alternated: main, branch, main, branch (BLAS on one thread)
out=/work/studies/s15/foldpath/ab
mkdir -p $out
for round in 1 2; do
  for tree in /work/main /work/wt/foldpath; do
    name=$(basename $tree)
    (cd $tree && OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=$tree:$tree/benchmarks /work/main/.venv/bin/python /work/studies/s15/foldpath/scripts/ab_replay.py oc 3) > $out/replay_${name}_$round.txt 2>&1
    (cd $tree && OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=$tree:$tree/benchmarks /work/main/.venv/bin/python /work/studies/s15/foldpath/scripts/parts.py oc 3) > $out/parts_${name}_$round.txt 2>&1
    echo "$(date -u +%T) $name $round $(uptime | sed 's/.*load/load/')" >> $out/order.txt
  done
done
