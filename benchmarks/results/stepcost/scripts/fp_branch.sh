#!/bin/bash
# fingerprints of the branch checkout: $1 = tag
cd /work/wt/stepcost
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=/work/wt/stepcost
P=/work/main/.venv/bin/python; O=/work/studies/s13/stepcost
$P benchmarks/fingerprint_records.py 250 0 batch,std,pl,oc > $O/fp_$1_0.txt 2>&1
$P benchmarks/fingerprint_records.py 250 all batch,std,oc,inv > $O/fp_$1_all.txt 2>&1
$P $O/fp_vp.py std,oc,inv > $O/fp_$1_vp.txt 2>&1
for f in 0 all vp; do cmp -s $O/fp_main_$f.txt $O/fp_$1_$f.txt && echo "$f same" || echo "$f DIFFER"; done > $O/fp_$1_cmp.txt
