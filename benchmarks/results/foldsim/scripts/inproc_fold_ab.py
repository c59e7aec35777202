"""In-process lockstep A/B of the whole update and of its fold (``marginalize``).

main's package (copied as ``swf_gtsam_main``, see inproc_ab.py) and the branch's: step k of
one then step k of the other (order alternating per step), R rounds; per step the smallest
CPU time (thread_time) of the rounds, of ``update`` and of the ``marginalize`` call inside it
(a thread-time wrapper around ``marginalization.marginalize``; its overhead is in both).
Usage (from the branch checkout):
  PYTHONPATH=. python inproc_fold_ab.py MAIN_COPY_PARENT [data] [rounds] [policy]
"""
import importlib, sys, time
import numpy as np

parent = sys.argv[1]
data = sys.argv[2] if len(sys.argv) > 2 else "victoria-park"
rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 3
policy = sys.argv[4] if len(sys.argv) > 4 else "oc"
sys.path.insert(0, parent)
clock = time.thread_time


def record(pkg_name):
    runner = importlib.import_module(pkg_name + ".experiments.runner")
    sm_mod = importlib.import_module(pkg_name + ".window.smoother")
    marg = importlib.import_module(pkg_name + ".window.marginalization")
    odo_cls = importlib.import_module(pkg_name + ".factors.odometry").OdometryFactor
    if data == "sim":
        sim = importlib.import_module(pkg_name + ".simulation")
        stream = sim.simulate(sim.SimulationConfig(n_steps=1000, seed=0))
        config = runner.WindowConfig()
    else:
        ds = importlib.import_module(pkg_name + ".datasets")
        stream = ds.load_victoria_park(half=True, max_steps=None)
        config = runner.WindowConfig(map_size=None)
    cls = sm_mod.SlidingWindowSmoother
    plain = cls.update
    inputs = []
    def update(self, *a, **kw):
        inputs.append((a, kw))
        return plain(self, *a, **kw)
    cls.update = update
    try:
        runner.run_smoother(stream, policy, config)
    finally:
        cls.update = plain
    odo = np.array([len(a[0]) == 1 and isinstance(list(a[0])[0], odo_cls) if a else False for a, _ in inputs])
    fold_time = [0.0]
    plain_marg = marg.marginalize
    def timed(*a, **kw):
        t0 = clock()
        try:
            return plain_marg(*a, **kw)
        finally:
            fold_time[0] += clock() - t0
    marg.marginalize = timed
    return cls, config.smoother_config(policy), inputs, odo, fold_time


A = record("swf_gtsam_main")
B = record("swf_gtsam")
assert len(A[2]) == len(B[2])
n = len(A[2])
best = {name: np.full(n, np.inf) for name in ("main", "branch")}
fold = {name: np.full(n, np.inf) for name in ("main", "branch")}
for r in range(rounds):
    sa, sb = A[0](config=A[1]), B[0](config=B[1])
    for k in range(n):
        order = (("main", sa, A[2][k], A[4]), ("branch", sb, B[2][k], B[4]))
        if (k + r) % 2:
            order = order[::-1]
        for name, s, (a, kw), ft in order:
            ft[0] = 0.0
            t0 = clock(); s.update(*a, **kw); t = clock() - t0
            best[name][k] = min(best[name][k], t)
            fold[name][k] = min(fold[name][k], ft[0])
    ea = np.concatenate([sa.state.estimate[k] for k in sorted(sa.state.estimate)])
    eb = np.concatenate([sb.state.estimate[k] for k in sorted(sb.state.estimate)])
    assert ea.tobytes() == eb.tobytes(), "final estimates differ"
odo = A[3]
q = n // 10
def line(name, d):
    t = 1e3 * d[name]
    return (f"{name:7s} median {np.median(t):.4f}  odometry-only {np.median(t[odo]):.4f}  other {np.median(t[~odo]):.4f}"
            f"  first10% {np.median(t[:q]):.4f}  last10% {np.median(t[-q:]):.4f} ms")
print(f"{data} {policy}, {n} steps ({odo.sum()} odometry-only), {rounds} rounds, CPU ms per step (per step min)")
for label, d in (("update", best), ("marginalize", fold)):
    print(f"-- {label}")
    print(line("main", d)); print(line("branch", d))
    ratio = d["branch"] / d["main"]
    print(f"branch/main: median of per-step ratios {np.median(ratio):.4f} (odometry-only {np.median(ratio[odo]):.4f});"
          f" ratio of medians {np.median(d['branch'])/np.median(d['main']):.4f}"
          f" (odometry-only {np.median(d['branch'][odo])/np.median(d['main'][odo]):.4f})")
print("final estimates equal")
