#!/bin/bash
# fingerprints, main then branch, back to back: fp.sh TAG
tag=$1; out=/work/studies/s15/solvepath/fp; mkdir -p $out
for which in main branch; do
  if [ $which = main ]; then d=/work/main; else d=/work/wt/solvepath; fi
  for m in 0 all; do
    (cd $d && PYTHONPATH=. /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 $m batch,std,pl,oc,inv) > $out/${tag}_${which}_$m.txt 2>&1
  done
done
for m in 0 all; do
  if diff -q $out/${tag}_main_$m.txt $out/${tag}_branch_$m.txt; then echo "$m SAME"; else echo "$m DIFF"; fi
done
