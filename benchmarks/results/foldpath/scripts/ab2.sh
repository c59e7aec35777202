#!/bin/bash
# replay only, main/branch alternated 3 rounds (BLAS on one thread)
out=/work/studies/s15/foldpath/ab2
mkdir -p $out
for round in 1 2 3; do
  for tree in /work/main /work/wt/foldpath; do
    name=$(basename $tree)
    (cd $tree && OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=$tree:$tree/benchmarks /work/main/.venv/bin/python /work/studies/s15/foldpath/scripts/ab_replay.py oc 3) > $out/replay_${name}_$round.txt 2>&1
    echo "$(date -u +%T) $name $round $(uptime | sed 's/.*load/load/') $(cat $out/replay_${name}_$round.txt)" >> $out/order.txt
  done
done
