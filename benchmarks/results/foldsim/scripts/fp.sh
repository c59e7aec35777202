#!/bin/bash
# fp.sh TAG: the brief's fingerprints of the branch worktree, compared with main's
cd /work/wt/foldsim
out=/work/studies/s19/foldsim/fp
PYTHONPATH=. /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 0 batch,std,pl,oc,inv > $out/$1_0.txt 2>&1
PYTHONPATH=. /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 all batch,std,pl,oc,inv > $out/$1_all.txt 2>&1
for m in 0 all; do
  if cmp -s $out/main_$m.txt $out/$1_$m.txt; then echo "$1 $m: same as main"; else echo "$1 $m: DIFFERS"; diff $out/main_$m.txt $out/$1_$m.txt; fi
done
