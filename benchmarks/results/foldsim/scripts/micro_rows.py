"""Time the pieces of _all_rows_on on captured sim folds (in a loop)."""
import sys, time
sys.path.insert(0, "/work/wt/foldsim/tests"); sys.path.insert(0, "/work/wt/foldsim")
import numpy as np
import test_fold_rows_many as T
from swf_gtsam.window import linear_system
from swf_gtsam.factors import kernels
from swf_gtsam.simulation import SimulationConfig, simulate
cases = T._captured_folds("oc", 0, 60, 3)
cases = [c for c in cases if any(np.count_nonzero(m) >= 8 for _, m in c[0])][:40]
print(len(cases))
clock = time.perf_counter
def t(fn, reps=7):
    best = np.inf
    for _ in range(reps):
        t0 = clock()
        for c in cases: fn(c)
        best = min(best, clock() - t0)
    return 1e6 * best / len(cases)
print("_all_rows_on", t(lambda c: linear_system._all_rows_on(*c)))
def acc_only(c):
    picks, source, column_map, size, x_hat, x_star = c
    H = np.zeros((size, size)); g = np.zeros(size)
    for group, mask in picks:
        rows = mask.nonzero()[0]
        code, packed = group.kernel
        cols = column_map[group.column_block(source)[rows]]
        kernels.group_accumulate(code, packed[rows], group.node[rows], group.sqrt_information[rows], x_hat, x_star, group.pose_columns, False, cols, H, g, True)
print("accumulate loop", t(acc_only))
pre = []
for picks, source, column_map, size, x_hat, x_star in cases:
    for group, mask in picks:
        rows = mask.nonzero()[0]; code, packed = group.kernel
        pre.append((code, packed[rows], group.node[rows], group.sqrt_information[rows], x_hat, x_star, group.pose_columns, False, column_map[group.column_block(source)[rows]], np.zeros((size, size)), np.zeros(size), True))
n = len(pre)
best = np.inf
for _ in range(7):
    t0 = clock()
    for a in pre: kernels.group_accumulate(*a)
    best = min(best, clock() - t0)
print("group_accumulate per group", 1e6 * best / n)
best = np.inf
for _ in range(7):
    t0 = clock()
    for a in pre: kernels.group_errors(a[0], a[1], a[2], a[3], a[4], a[6])
    best = min(best, clock() - t0)
print("group_errors per group", 1e6 * best / n)
