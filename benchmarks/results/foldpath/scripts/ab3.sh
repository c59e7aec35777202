#!/bin/bash
out=/work/studies/s15/foldpath/ab3
mkdir -p $out
T=/work/studies/s15/foldpath/trees
for round in 1 2; do
  for tree in /work/main $T/939600b $T/6a1bc8d $T/688211c $T/a4611e9 /work/wt/foldpath; do
    name=$(basename $tree)
    r=$(cd $tree && OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=$tree:$tree/benchmarks /work/main/.venv/bin/python /work/studies/s15/foldpath/scripts/ab_replay.py oc 3 2>&1)
    echo "$(date -u +%T) $name $round $(uptime | sed 's/.*load average: //') $r" >> $out/order.txt
  done
done
