#!/bin/bash
T=$1; TAG=$2; shift 2
cd $T
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
PYTHONPATH=$T:$T/benchmarks /work/main/.venv/bin/python /work/studies/s13/fold1/fp/vp_fp.py all std,pl,oc,inv "$@" > /work/studies/s13/fold1/fp/vp_all_$TAG.txt 2>&1
PYTHONPATH=$T:$T/benchmarks /work/main/.venv/bin/python /work/studies/s13/fold1/fp/vp_fp.py 0 std,oc,inv 1500 > /work/studies/s13/fold1/fp/vp_0_$TAG.txt 2>&1
