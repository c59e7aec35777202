#!/bin/bash
# A/B alternated: bench_lm_switches (phase timers) and bench_lockstep, main then branch
out=/work/studies/s14/solvefast/bench
mkdir -p $out
for round in 1; do
for tree in /work/main /work/wt/solvefast; do
  name=$(basename $tree)
  cd $tree && OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:benchmarks /work/main/.venv/bin/python benchmarks/bench_lm_switches.py --data victoria-park --policy oc --repeats 3 --clock cpu > $out/lm_${name}_$round.md 2>&1
done
for tree in /work/main /work/wt/solvefast; do
  name=$(basename $tree)
  cd $tree && OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:benchmarks /work/main/.venv/bin/python benchmarks/bench_lockstep.py --data victoria-park --repeats 2 > $out/lockstep_${name}_$round.md 2>&1
done
done
echo done > $out/done
