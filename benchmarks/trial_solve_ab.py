"""Micro A/B of LM's damped trial solve: the scipy path against the compiled call, one process.

Old: ``dense.damped_factor`` (Fortran copy, ``lam`` on the diagonal, ``scipy.linalg.lapack.
dpotrf``), ``scipy.linalg.lapack.dpotrs``, ``dense.finite_factor_and_step`` (the body of
``solve_damped`` before the compiled call). New: ``trial_kernel.damped_step``. Both on the same
random SPD ``H`` (n x n) and right-hand side; checked equal bitwise first. Per size, R rounds of
N calls each, old and new alternating; printed: the smallest per-call time (us) of the rounds.
Usage: PYTHONPATH=. python benchmarks/trial_solve_ab.py [sizes=60,70,80,83,90] [R=15] [N=2000]
"""

from __future__ import annotations

import sys
import time

import numpy as np
import scipy.linalg

from swf_gtsam.window.dense import damped_factor, finite_factor_and_step
from swf_gtsam.window.trial_kernel import damped_step


def old(H: np.ndarray, lam: float, neg_g: np.ndarray) -> np.ndarray:
    factor = damped_factor(H, lam)
    assert factor is not None
    x, info = scipy.linalg.lapack.dpotrs(factor, neg_g, lower=False)
    assert info == 0 and finite_factor_and_step(factor, x)
    return np.asarray(x)


def new(H: np.ndarray, lam: float, neg_g: np.ndarray) -> np.ndarray:
    x, ok = damped_step(H, lam, neg_g)
    assert ok
    return x


def main() -> None:
    sizes = [int(s) for s in (sys.argv[1] if len(sys.argv) > 1 else "60,70,80,83,90").split(",")]
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 15
    calls = int(sys.argv[3]) if len(sys.argv) > 3 else 2000
    rng = np.random.default_rng(0)
    print("n     old_us  new_us  new/old")
    for n in sizes:
        A = rng.normal(size=(n, n))
        H = A @ A.T + 1e-3 * np.eye(n)
        neg_g = rng.normal(size=n)
        lam = 1e-5
        assert old(H, lam, neg_g).tobytes() == new(H, lam, neg_g).tobytes()
        best = {"old": np.inf, "new": np.inf}
        for r in range(rounds):
            order = (("old", old), ("new", new)) if r % 2 == 0 else (("new", new), ("old", old))
            for name, fn in order:
                t0 = time.thread_time()
                for _ in range(calls):
                    fn(H, lam, neg_g)
                best[name] = min(best[name], (time.thread_time() - t0) / calls * 1e6)
        print(f"{n:<5} {best['old']:7.2f} {best['new']:7.2f} {best['new'] / best['old']:8.3f}")


if __name__ == "__main__":
    main()
