#!/bin/bash
# usage: run_lockstep.sh TAG TREE... (writes to /work/studies/s12/invcost/lockstep/)   (each tree's bench_lockstep, same invocation, one after the other)
tag=$1; shift
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
for tree in "$@"; do
  name=$(basename $tree)
  (cd $tree && PYTHONPATH=$tree nice /work/main/.venv/bin/python benchmarks/bench_lockstep.py --data sim --ours std,inv --peers , --steps 400 --repeats 3 --out /work/studies/s12/invcost/lockstep/${tag}_${name}) > /work/studies/s12/invcost/lockstep/${tag}_${name}.txt 2>&1
done
