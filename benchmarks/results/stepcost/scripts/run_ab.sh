#!/bin/bash
# Side by side: main (/work/main) and branch stepcost (/work/wt/stepcost), alternating, BLAS on one thread.
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
O=/work/studies/s13/stepcost/ab
P=/work/main/.venv/bin/python
for data in victoria-park sim; do
  for round in 1 2; do
    for side in main stepcost; do
      dir=/work/main; [ $side = stepcost ] && dir=/work/wt/stepcost
      echo "$(date -u +%H:%M:%S) $data round $round $side ($(cd $dir && git rev-parse --short HEAD))" >> $O/log.txt
      (cd $dir && PYTHONPATH=. $P benchmarks/bench_lockstep.py --data $data --repeats 2 --out $O/${data}_${side}_r$round > $O/${data}_${side}_r$round.txt 2>&1)
    done
  done
done
echo "$(date -u +%H:%M:%S) done" >> $O/log.txt
