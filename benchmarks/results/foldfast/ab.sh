#!/bin/bash
# A/B: main's code (e7aacd8 worktree) vs this branch, alternated, same script
out=$1; shift
for i in 1 2; do
  for side in base new; do
    if [ $side = base ]; then code=/work/wt/foldfast_base; else code=/work/wt/foldfast_check; fi
    echo "== $side ($code) pass $i" >> $out
    (cd $code && OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=$code /work/main/.venv/bin/python /work/wt/foldfast/benchmarks/bench_step_parts.py "$@" >> $out 2>&1)
    uptime >> $out
  done
done
echo finished >> $out
