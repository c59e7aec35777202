"""inv's landmark NEES against the batch MAP's over simulate's per-run files (issue 19's target).

Usage: python ratio_runs.py SOURCE [SOURCE ...]; a source is a directory of simulate's
``runs/run_*.json`` with the estimators ``batch`` and ``inv``, or a text file whose line
``per-run (seed inv batch): S:INV/BATCH ...`` lists them (``inv_gauge_pose/ratio_ci.txt``: the
decomposition's per-seed means, which reproduce the recorded 50-run study; no worst error there). Prints, over all runs and per directory, the means,
their ratio with a paired bootstrap 95% CI (20000 resamples of runs, rng seed 0) and
P(ratio <= 1.3), the per-run t-interval of ``inv - 1.3 batch`` and the runs above 15 m.
"""

import json
import sys
from pathlib import Path

import numpy as np


def load(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    inv, batch, worst, seeds = [], [], [], []
    if folder.is_file():
        for line in folder.read_text().splitlines():
            if line.startswith("per-run (seed inv batch):"):
                for token in line.split(":", 1)[1].split():
                    seed, values = token.split(":")
                    a, b = values.split("/")
                    seeds.append(int(seed))
                    inv.append(float(a))
                    batch.append(float(b))
                    worst.append(np.nan)
        return np.array(inv), np.array(batch), np.array(worst), seeds
    for f in sorted(folder.glob("run_*.json")):
        run = json.loads(f.read_text())
        est = run["estimators"]
        inv.append(est["inv"]["landmark_nees_mean"])
        batch.append(est["batch"]["landmark_nees_mean"])
        worst.append(est["inv"]["position_error_max"])
        seeds.append(run["seed"])
    return np.array(inv), np.array(batch), np.array(worst), seeds


def report(label: str, a: np.ndarray, b: np.ndarray, worst: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(a), size=(20000, len(a)))
    r = a[idx].mean(1) / b[idx].mean(1)
    lo, hi = np.percentile(r, [2.5, 97.5])
    d = a - 1.3 * b
    half = 1.96 * d.std(ddof=1) / np.sqrt(len(d))
    known = worst[np.isfinite(worst)]
    above = f"{int((known > 15).sum())} of {len(known)}" if len(known) else "not in the source"
    print(f"{label}: {len(a)} runs; landmark NEES inv {a.mean():.3f}, batch {b.mean():.3f}, "
          f"ratio {a.mean() / b.mean():.3f}, 95% CI [{lo:.3f}, {hi:.3f}], "
          f"P(ratio <= 1.3) {(r <= 1.3).mean():.3f}; inv - 1.3 batch {d.mean():.3f} "
          f"[{d.mean() - half:.3f}, {d.mean() + half:.3f}]; inv runs above 15 m {above}")


def main(argv: list[str]) -> None:
    parts = [(arg, *load(Path(arg))) for arg in argv]
    for arg, a, b, w, seeds in parts:
        report(f"{arg} (seeds {min(seeds)}-{max(seeds)})", a, b, w)
    if len(parts) > 1:
        report("all", *(np.concatenate([p[i] for p in parts]) for i in (1, 2, 3)))


if __name__ == "__main__":
    main(sys.argv[1:])
