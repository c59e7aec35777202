#!/bin/bash
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
O=/work/studies/s13/stepcost/ab; P=/work/main/.venv/bin/python
for round in 1 2; do for side in main stepcost; do
  dir=/work/main; [ $side = stepcost ] && dir=/work/wt/stepcost
  echo "$(date -u +%H:%M:%S) phases round $round $side" >> $O/log.txt
  (cd $dir && PYTHONPATH=.:benchmarks $P /work/studies/s13/stepcost/phases_growth.py > $O/phases_${side}_r$round.txt 2>&1)
done; done
echo "$(date -u +%H:%M:%S) phases done" >> $O/log.txt
