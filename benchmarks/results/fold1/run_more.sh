#!/bin/bash
F=/work/studies/s13/fold1/frozen
O=/work/studies/s13/fold1/ab
PY=/work/main/.venv/bin/python
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
for T in main branch; do
  (cd $F/$T && PYTHONPATH=$F/$T:$F/$T/benchmarks $PY /work/studies/s13/fold1/fold_timers.py oc 3) > $O/parts_${T}.txt 2>&1
done
echo "parts2 done $(date)" >> $O/times.txt
for T in branch main; do
  (cd $F/$T && PYTHONPATH=$F/$T:$F/$T/benchmarks $PY benchmarks/bench_lockstep.py --data victoria-park --repeats 2 --out $O/lockstep2_$T) > $O/lockstep2_$T.log 2>&1
  echo "lockstep2 $T done $(date)" >> $O/times.txt
done
