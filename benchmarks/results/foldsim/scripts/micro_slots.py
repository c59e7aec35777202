"""_dropped_slots (the tried early-stopping scan, foldsim/dropped/dropped_slots.diff: apply it to run this) against the full scan on captured fold states (thread time, in a loop)."""
import os, sys, time, copy
sys.path.insert(0, "/work/wt/foldsim/benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
import swf_gtsam.window.marginalization as M
DATA = os.environ.get("DATA", "sim")
stream = load(DATA, 400 if DATA == "sim" else 2000)
config = WindowConfig() if DATA == "sim" else WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
cap = []
plain = M._dropped_slots
def grab(st, drop, groups, touching):
    cap.append((copy.copy(st.factors), set(st.held_out), set(drop), groups, touching))
    return plain(st, drop, groups, touching)
M._dropped_slots = grab
sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
for a, kw in inputs:
    sm.update(*a, **kw)
M._dropped_slots = plain
class S:  # the fields _dropped_slots reads
    pass
states = []
for factors, held, drop, groups, touching in cap[50:]:
    s = S(); s.factors = factors; s.held_out = held
    states.append((s, drop, groups, touching))
def full(s, drop):
    if len(drop) == 1:
        (gone,) = drop
        return [k for k, f in s.factors.items() if gone in f.keys]
    return [k for k, f in s.factors.items() if not drop.isdisjoint(f.keys)]
assert all(plain(*c) == full(c[0], c[1]) for c in states)
clock = time.thread_time
for name, fn in (("full scan", lambda c: full(c[0], c[1])), ("_dropped_slots", lambda c: plain(*c))) * 2:
    best = np.inf
    for _ in range(5):
        t0 = clock()
        for c in states: fn(c)
        best = min(best, clock() - t0)
    print(f"{DATA} {name:15s} {1e6 * best / len(states):.2f} us per fold ({len(states)} folds, mean factors {np.mean([len(c[0].factors) for c in states]):.0f})")
pos = []
for s, drop, groups, touching in states:
    keys = list(s.factors)
    found = full(s, drop)
    pos.append((len(drop), keys.index(found[-1]) + 1 if found else 0, len(keys), touching, sum(len(g.factors) for g in groups)))
pos = np.array(pos)
one = pos[:, 0] == 1
print("single drop: median last position", np.median(pos[one, 1]), "of", np.median(pos[one, 2]), "; multi:", np.median(pos[~one, 1]) if (~one).any() else None, "; groups hold all:", np.mean(pos[:, 4] == pos[:, 2]))
