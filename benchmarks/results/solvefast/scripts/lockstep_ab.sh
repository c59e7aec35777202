#!/bin/bash
out=/work/studies/s14/solvefast/bench
for tree in /work/main /work/wt/solvefast; do
  name=$(basename $tree)
  cd $tree && OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:benchmarks /work/main/.venv/bin/python benchmarks/bench_lockstep.py --data victoria-park --repeats 2 > $out/lockstep_${name}.md 2>&1
done
echo done > $out/lockstep.done
