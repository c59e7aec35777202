import json, sys, numpy as np
d = json.load(open(sys.argv[1]))
n = {k: np.array(v, float) for k, v in d['nees'].items()}
e = {k: np.array(v, float) for k, v in d['errors_local'].items()}
names = [k for k in n if k != 'batch']
print("step  batchNEES " + " ".join(f"{k:>6s}" for k in names) + " | |e-e_batch| pos " + " ".join(f"{k:>6s}" for k in names) + " | hdg diff")
for k in range(24, 1000, 25):
    print(f"{k:4d} {n['batch'][k]:7.2f}  " + " ".join(f"{n[m][k]:6.1f}" for m in names) + " | " +
          " ".join(f"{np.hypot(*(e[m][k,:2]-e['batch'][k,:2])):6.3f}" for m in names) + " | " +
          " ".join(f"{e[m][k,2]-e['batch'][k,2]:+7.4f}" for m in names) + f" | batch err {np.hypot(*e['batch'][k,:2]):.3f}")
