#!/bin/bash
cd /work/wt/solvefast
PYTHONPATH=. /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 0 batch,std,pl,oc,inv > /work/studies/s14/solvefast/fp_br_0.txt
PYTHONPATH=. /work/main/.venv/bin/python benchmarks/fingerprint_records.py 250 all batch,std,pl,oc,inv > /work/studies/s14/solvefast/fp_br_all.txt
diff /work/studies/s14/solvefast/fp_main_0.txt /work/studies/s14/solvefast/fp_br_0.txt && diff /work/studies/s14/solvefast/fp_main_all.txt /work/studies/s14/solvefast/fp_br_all.txt && echo FINGERPRINTS SAME
