"""In-process lockstep A/B: main's package (copied as ``swf_gtsam_main``) and the branch's,
step k of one then step k of the other (order alternating per step), R rounds; per step the
smallest CPU time (thread_time) of the rounds. Usage (from the branch checkout):
  PYTHONPATH=. python inproc_ab_switch.py MAIN_COPY_PARENT [data] [rounds] [policy] [switches]
switches: comma-separated SmootherConfig switches turned on in both (default: none).
Copied from benchmarks/results/solvepath/scripts/inproc_ab.py; the switches, the count of
skipped solves and a per-step check that both give the same results' error bytes are added.
"""
import dataclasses, importlib, sys, time
import numpy as np

parent = sys.argv[1]
data = sys.argv[2] if len(sys.argv) > 2 else "victoria-park"
rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 3
policy = sys.argv[4] if len(sys.argv) > 4 else "oc"
switches = sys.argv[5].split(",") if len(sys.argv) > 5 and sys.argv[5] != "none" else []
sys.path.insert(0, parent)


def record(pkg_name):
    runner = importlib.import_module(pkg_name + ".experiments.runner")
    sm_mod = importlib.import_module(pkg_name + ".window.smoother")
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
    cfg = dataclasses.replace(config.smoother_config(policy), **{k: True for k in switches})
    return cls, cfg, inputs, odo


A = record("swf_gtsam_main")
B = record("swf_gtsam")
assert len(A[2]) == len(B[2])
n = len(A[2])
best = {"main": np.full(n, np.inf), "branch": np.full(n, np.inf)}
skipped = {"main": 0, "branch": 0}
errors = {"main": [], "branch": []}
clock = time.thread_time
for r in range(rounds):
    sa, sb = A[0](config=A[1]), B[0](config=B[1])
    for k in range(n):
        order = (("main", sa, A[2][k]), ("branch", sb, B[2][k]))
        if (k + r) % 2:
            order = order[::-1]
        for name, s, (a, kw) in order:
            t0 = clock(); res = s.update(*a, **kw); t = clock() - t0
            if r == 0:
                skipped[name] += res.solve_skipped
                errors[name].append(res.error)
            if t < best[name][k]:
                best[name][k] = t
    ea = np.concatenate([sa.state.estimate[k] for k in sorted(sa.state.estimate)])
    eb = np.concatenate([sb.state.estimate[k] for k in sorted(sb.state.estimate)])
    assert ea.tobytes() == eb.tobytes(), "final estimates differ"
    if r == 0:
        assert np.array(errors["main"]).tobytes() == np.array(errors["branch"]).tobytes(), "errors differ"
odo = A[3]
q = n // 10
def line(name):
    t = 1e3 * best[name]
    return (f"{name:7s} median {np.median(t):.3f}  odometry-only {np.median(t[odo]):.3f}  other {np.median(t[~odo]):.3f}"
            f"  first10% {np.median(t[:q]):.3f}  last10% {np.median(t[-q:]):.3f} ms")
print(f"{data} {policy} switches={'+'.join(switches) or 'none'}, {n} steps ({odo.sum()} odometry-only), "
      f"skipped main {skipped['main']} branch {skipped['branch']}, {rounds} rounds, CPU ms per step (per step min)")
print(line("main")); print(line("branch"))
ratio = best["branch"] / best["main"]
print(f"branch/main: median of per-step ratios {np.median(ratio):.4f} (odometry-only {np.median(ratio[odo]):.4f});"
      f" ratio of medians {np.median(best['branch'])/np.median(best['main']):.4f}"
      f" (odometry-only {np.median(best['branch'][odo])/np.median(best['main'][odo]):.4f}); final estimates and per-step errors equal")
