#!/bin/bash
set -x
cd /work/wt/lmsched
PY=/work/main/.venv/bin/python
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
export PYTHONPATH=$PWD:$PWD/benchmarks
R=benchmarks/results/lm_switches
for p in std pl inv; do
  $PY benchmarks/lm_trials.py --data victoria-park --policy $p --option skip_solve_for_odometry > $R/lm_trials_victoria-park_${p}_skip_solve_for_odometry.txt 2>&1
done
