#!/bin/bash
# seeds 0-49 at --iterations 10 then 1, diagnose_inv.py, map kept, one core
cd /work/wt/invread
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
for it in 10 1; do
  for s in $(seq 0 49); do
    out=/work/studies/s18/invread/it$it/seed$s
    [ -s $out.json ] && continue
    PYTHONPATH=. /work/main/.venv/bin/python benchmarks/diagnose_inv.py --seed $s --estimators inv --no-null --every 10 --iterations $it --out $out.json > $out.txt 2>&1
  done
done
echo done
