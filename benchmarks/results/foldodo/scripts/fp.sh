#!/bin/bash
# fingerprints of the branch's tree, compared with main's (run from the branch checkout)
tag=$1
out=${OUT:-/work/studies/s16/foldodo/fp}
cd "${TREE:-/work/wt/foldodo}"
PYTHONPATH=. /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 0 batch,std,pl,oc,inv > $out/${tag}_0.txt
PYTHONPATH=. /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 all batch,std,pl,oc,inv > $out/${tag}_all.txt
cmp $out/main_0.txt $out/${tag}_0.txt && cmp $out/main_all.txt $out/${tag}_all.txt && echo "FP $tag EQUAL" || echo "FP $tag DIFFER"
