#!/bin/bash
# A/B: main's code (a frozen checkout) vs this branch's (a frozen checkout), alternated twice,
# the same benchmark script (this branch's) on both: ab.sh OUT SCRIPT ARGS...
out=$1; script=$2; shift 2
for i in 1 2; do
  for side in main branch; do
    code=/work/studies/s13/studytime/src_$side
    echo "== $side ($code) pass $i" >> $out
    (cd $code && OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=$code \
      /work/main/.venv/bin/python /work/wt/studytime/benchmarks/$script "$@" >> $out 2>&1)
    uptime >> $out
  done
done
echo finished >> $out
