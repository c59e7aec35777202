#!/bin/bash
# one process alone, then two at once, each timing runs 3 and 4 of the study task (CPU and wall)
cd /work/studies/s13/studytime/src_main
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=$PWD
P=/work/studies/s13/studytime/per_run.py
echo "== alone"; uptime; /work/main/.venv/bin/python $P 3 4
echo "== two at once"; uptime
/work/main/.venv/bin/python $P 3 4 > /tmp/st/c1.txt & /work/main/.venv/bin/python $P 3 4 > /tmp/st/c2.txt; wait
cat /tmp/st/c1.txt /tmp/st/c2.txt; uptime
