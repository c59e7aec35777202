"""Per-step bitwise digest of replayed runs with solver switches on (to compare checkouts).

Usage: PYTHONPATH=<checkout> python digest_switch.py PACKAGE DATA POLICIES SWITCHES
  PACKAGE: swf_gtsam (or swf_gtsam_main, a renamed copy on PYTHONPATH)
  DATA: victoria-park (first half, every map landmark kept) or sim (seed 0, 1000 steps)
  POLICIES: comma-separated (oc,std,pl,inv); SWITCHES: comma-separated SmootherConfig
  switches to turn on ("none": the default).
The stream's updates are recorded through the runner with the default window, then replayed
on a fresh smoother with the switches. Each step's digest takes the UpdateResult's fields,
every estimate and delta (sorted keys), the marginal prior (window part: information,
gradient, constant, keys, prior estimates; a MappedPrior's gain and map point as well) and the
newest pose's marginal covariance. Printed: per policy the sha256 of all steps, the skipped
solves and the number of steps.
"""
import dataclasses, hashlib, importlib, sys
import numpy as np

pkg, data, policies, switches = sys.argv[1], sys.argv[2], sys.argv[3].split(","), sys.argv[4]
switches = [] if switches == "none" else switches.split(",")
runner = importlib.import_module(pkg + ".experiments.runner")
sm_mod = importlib.import_module(pkg + ".window.smoother")
parallel = importlib.import_module(pkg + ".experiments.parallel")
if data == "sim":
    sim = importlib.import_module(pkg + ".simulation")
    stream = sim.simulate(sim.SimulationConfig(n_steps=1000, seed=0))
    config = runner.WindowConfig()
else:
    stream = importlib.import_module(pkg + ".datasets").load_victoria_park(half=True, max_steps=None)
    config = runner.WindowConfig(map_size=None)
cls = sm_mod.SlidingWindowSmoother


def arr(h, a):
    h.update(np.ascontiguousarray(np.asarray(a, dtype=float)).tobytes())


def digest_step(h, s, res):
    for f in dataclasses.fields(res):
        v = getattr(res, f.name)
        h.update(f.name.encode())
        if isinstance(v, float):
            h.update(np.float64(v).tobytes())
        elif isinstance(v, dict):
            h.update(repr(sorted((k, np.float64(x).tobytes()) for k, x in v.items())).encode())
        else:
            h.update(repr(v).encode())
    st = s.state
    for k in sorted(st.estimate):
        h.update(repr(k).encode()); arr(h, st.estimate[k])
    for k in sorted(st.delta):
        h.update(repr(k).encode()); arr(h, st.delta[k])
    pr = st.prior
    if pr is not None:
        base = getattr(pr, "window", pr)
        arr(h, base.information); arr(h, base.gradient); arr(h, [base.constant])
        h.update(repr(pr.keys).encode())
        for k in sorted(pr.prior_estimates):
            arr(h, pr.prior_estimates[k])
        for name in ("gain", "map_point"):
            if hasattr(pr, name):
                arr(h, getattr(pr, name))
    poses = [k for k in st.solve_layout().keys if st.kinds[k].is_pose]
    if poses:
        arr(h, s.marginalCovariance(poses[-1]))


with parallel.single_blas_thread():
    for policy in policies:
        inputs = []
        plain = cls.update

        def update(self, *a, **kw):
            inputs.append((a, kw))
            return plain(self, *a, **kw)

        cls.update = update
        try:
            runner.run_smoother(stream, policy, config)
        finally:
            cls.update = plain
        cfg = dataclasses.replace(config.smoother_config(policy), **{k: True for k in switches})
        s = cls(config=cfg)
        h = hashlib.sha256()
        skipped = 0
        for a, kw in inputs:
            res = s.update(*a, **kw)
            skipped += bool(getattr(res, "solve_skipped", False))
            digest_step(h, s, res)
        print(data, policy, "+".join(switches) or "none", "steps", len(inputs), "skipped", skipped,
              h.hexdigest()[:16], flush=True)
