#!/bin/bash
# fingerprints: main then branch, back to back; $1 = tag
out=/work/studies/s15/foldpath/fp
for tree in /work/main /work/wt/foldpath; do
  name=$(basename $tree)
  for m in 0 all; do
    (cd $tree && OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 $m batch,std,pl,oc,inv > $out/${1}_${name}_$m.txt)
  done
done
for m in 0 all; do
  if cmp -s $out/${1}_main_$m.txt $out/${1}_foldpath_$m.txt; then echo "$1 $m SAME"; else echo "$1 $m DIFFER"; diff $out/${1}_main_$m.txt $out/${1}_foldpath_$m.txt; fi
done
