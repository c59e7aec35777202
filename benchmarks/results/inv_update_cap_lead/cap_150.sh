#!/bin/bash
# inv with the map and --max-update-step 0.5 on seeds 50-149 (50-69 chose the cap), beside the batch MAP
cd /work/studies/s18/lead/cap
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
O=/work/studies/s18/lead/cap150
/usr/bin/time -v env PYTHONPATH=$PWD /work/main/.venv/bin/python -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --runs 100 --seed 50 --map-size all --estimators batch,inv --max-update-step 0.5 --jobs 1 --quiet --out $O > $O.log 2>&1
