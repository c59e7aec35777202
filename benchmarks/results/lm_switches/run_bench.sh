#!/bin/bash
set -x
cd /work/wt/lmsched
PY=/work/main/.venv/bin/python
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
export PYTHONPATH=$PWD:$PWD/benchmarks
R=benchmarks/results/lm_switches
$PY benchmarks/bench_lm_switches.py --data victoria-park --policy oc --repeats 3 --out $R > /work/studies/s12/lmsched/bench_vp.log 2>&1
$PY benchmarks/bench_lm_switches.py --data sim --policy oc --repeats 3 --out $R > /work/studies/s12/lmsched/bench_sim.log 2>&1
for data in victoria-park sim; do
  for opt in stop_on_predicted_decrease stop_on_model_agreement skip_solve_for_odometry; do
    $PY benchmarks/lm_trials.py --data $data --policy oc --option $opt > $R/lm_trials_${data}_oc_${opt}.txt 2>&1
  done
  $PY benchmarks/lm_trials.py --data $data --policy oc --option stop_on_predicted_decrease --option stop_on_model_agreement --option skip_solve_for_odometry > $R/lm_trials_${data}_oc_all.txt 2>&1
done
