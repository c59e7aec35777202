#!/bin/bash
# lockstep VP half (map kept), main then branch, alternated twice; BLAS on one thread
out=/work/studies/s15/foldpath/lockstep
mkdir -p $out
for round in 1 2; do
  for tree in /work/main /work/wt/foldpath; do
    name=$(basename $tree)
    start=$(date -u +%T)
    (cd $tree && OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=$tree:$tree/benchmarks /work/main/.venv/bin/python benchmarks/bench_lockstep.py --data victoria-park --repeats 2 --out $out/vp_${name}_$round) > $out/vp_${name}_$round.txt 2>&1
    echo "$start-$(date -u +%T) $name $round $(uptime | sed 's/.*load/load/')" >> $out/order.txt
  done
done
