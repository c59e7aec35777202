#!/bin/bash
set -x
cd /work/wt/lmsched
PY=/work/main/.venv/bin/python
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
export PYTHONPATH=$PWD:$PWD/benchmarks
R=benchmarks/results/lm_switches
$PY benchmarks/bench_lm_switches.py --data victoria-park --policy oc --repeats 3 --clock cpu --out $R > /work/studies/s12/lmsched/bench_vp_cpu.log 2>&1
$PY benchmarks/bench_lm_switches.py --data sim --policy oc --repeats 3 --clock cpu --out $R > /work/studies/s12/lmsched/bench_sim_cpu.log 2>&1
