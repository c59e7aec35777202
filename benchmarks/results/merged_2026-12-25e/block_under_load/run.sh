#!/bin/bash
cd /work/main; export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:benchmarks
O=/work/studies/s17/lead/block
for i in 1 2; do for b in 1 50; do
  echo "== $i block $b $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)" >> $O/log.txt
  .venv/bin/python benchmarks/bench_lockstep.py --data sim --repeats 2 --block $b --out $O/sim_b${b}_$i > /dev/null 2>> $O/log.txt
done; done
echo "== done $(date -u +%H:%M:%S)" >> $O/log.txt
