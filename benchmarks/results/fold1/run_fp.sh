#!/bin/bash
# usage: run_fp.sh TREE TAG
T=$1; TAG=$2
cd $T
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
PYTHONPATH=$T /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 0 batch,std,pl,oc > /work/studies/s13/fold1/fp/fp_0_$TAG.txt 2>&1
PYTHONPATH=$T /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 all batch,std,oc,inv > /work/studies/s13/fold1/fp/fp_all_$TAG.txt 2>&1
