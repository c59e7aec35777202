#!/bin/bash
# ab.sh BRANCH_DIR TAG ROUNDS [data]: harness.py alternated main / branch (CPU clock, per step min of 3)
br=$1; tag=$2; rounds=${3:-2}; data=${4:-victoria-park}; S=/work/studies/s15/solvepath
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
for r in $(seq $rounds); do
  for which in main branch; do
    if [ $which = main ]; then d=/work/main; else d=$br; fi
    echo "== $which round $r $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)"
    (cd $d && PYTHONPATH=.:benchmarks /work/main/.venv/bin/python $S/scripts/harness.py $data oc 3)
  done
done 2>&1 | tee $S/ab_${tag}_${data}.txt
