"""inv's fold residuals, gauge turn and landmark NEES at two iteration caps, per seed (issue 19).

    PYTHONPATH=. python benchmarks/inv_fold_summary.py DEFAULT_DIR ONE_DIR
        [--recorded-default RUNS] [--recorded-one RUNS] [--closure 50] [--table FILE.md]

``DEFAULT_DIR`` and ``ONE_DIR`` hold ``seed<S>.json`` of ``benchmarks/diagnose_inv.py --seed S
--estimators inv --no-null --every 10 --iterations 10|1 --out ...`` (map kept). Per seed
(:func:`seed_row`): inv's landmark and pose NEES, the landmark NEES after the rigid fit of its
tracks onto the batch MAP's and the fit's angle (``final_angle``, window onto batch), the largest
fold residual of the run (pose position ``rho``, landmark ``delta``, heading) and in the first
loop closure (the ``--closure`` steps from ``k1``, the first map landmark re-activated from
step :data:`CLOSURE_FROM` on) and after
it, and the gauge turn (the rigid-fit angle of all states onto the batch MAP's, every batch
re-solve) before ``k1``, at the closure's end and at the end. Prints:

1. the reproduction of the recorded studies' per-run landmark and pose NEES (``--recorded-*``:
   ``runs/`` of ``swf-gtsam simulate``), the largest difference;
2. (a) paired, one iteration against the default: per residual, the seeds where it is lower,
   the median ratio, the mean difference with its bootstrap 95% CI (:func:`paired`) and the
   Wilcoxon signed-rank p;
3. (b) the per-seed landmark-NEES change against the change of ``|final_angle|`` (Spearman, with
   a bootstrap CI; least-squares slope), and the landmark NEES after the rigid fit both ways;
4. (c) at the default, the landmark-NEES excess over the batch MAP's against the largest fold
   residuals and ``|final_angle|`` (Spearman);
5. (d) where the gauge turn is made: the turn before ``k1``, across the closure, after it, and
   the share of its total variation in the closure window;
6. the fold shift's predicted turn (``shift_gauge`` of :func:`diagnose_inv.gauge_part`, summed
   over the folds between two re-solves, sign flipped: window onto batch) against the measured
   change of the gauge turn over the same steps (pooled Pearson / Spearman, slope).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import scipy.stats

RESIDUALS = ("rho_max", "delta_max", "heading_max")


def load_run(path: Path) -> dict[str, Any]:
    """One ``diagnose_inv.py --out`` file in arrays: folds, gauge turns, re-activations, scores."""
    d = json.loads(path.read_text())
    rows = sorted((int(k), r) for k, r in d["inv"].items() if "rho_max" in r)
    folds = {
        "step": np.array([k for k, _ in rows]),
        **{f: np.array([r.get(f, 0.0) for _, r in rows]) for f in RESIDUALS},
        **{
            f: np.array([r.get(f, np.nan) for _, r in rows])
            for f in ("shift_angle", "shift_gauge", "shift_max")
        },
    }
    rigid = sorted((int(k), c["angle"]) for k, c in d["rigid"]["inv"].items())
    return {
        "seed": d["args"]["seed"],
        "iterations": d["args"]["iterations"],
        "folds": folds,
        "gauge_step": np.array([k for k, _ in rigid]),
        "gauge": np.array([a for _, a in rigid]),
        "reactivated": sorted({int(r[0]) for r in d["reactivations"]}),
        "scores": d["scores"]["inv"],
        "batch_pose_nees": d["scores"]["batch"]["pose_nees_mean"],
    }


def load_dir(folder: str | Path) -> dict[int, dict[str, Any]]:
    """Every ``seed*.json`` of ``folder`` by seed."""
    runs = [load_run(p) for p in sorted(Path(folder).glob("seed*.json"))]
    return {r["seed"]: r for r in runs}


def window_max(steps: np.ndarray, values: np.ndarray, lo: int, hi: int) -> float:
    """The largest of ``values`` at ``lo <= steps < hi`` (0 if none)."""
    sel = (steps >= lo) & (steps < hi)
    return float(values[sel].max()) if sel.any() else 0.0


def angle_at(run: dict[str, Any], k: int) -> float:
    """The gauge turn at the last batch re-solve at or before step ``k`` (0 before the first)."""
    i = np.searchsorted(run["gauge_step"], k, side="right") - 1
    return float(run["gauge"][i]) if i >= 0 else 0.0


#: The first loop closure is the first re-activation at or after this step: the path's lap is
#: 201 steps (radius 16 m, 0.5 m a step) and the landmarks seen from the start come back in
#: sensing range (10 m) from about step 170; earlier re-activations (a landmark out of the
#: window for a few steps, seen again from nearby) close no loop.
CLOSURE_FROM = 170


def seed_row(
    run: dict[str, Any], closure: int, closure_from: int = CLOSURE_FROM
) -> dict[str, float]:
    """Per-seed numbers (module docstring); ``k1`` the first step at or after ``closure_from``
    with a re-activated map landmark (the first loop closure)."""
    f = run["folds"]
    sc = run["scores"]
    end = int(f["step"].max()) + 1
    k1 = next((k for k in run["reactivated"] if k >= closure_from), end)
    out: dict[str, float] = {
        "seed": run["seed"],
        "k1": k1,
        "lm_nees": sc["landmark_nees"],
        "lm_nees_aligned": sc["landmark_nees_aligned"],
        "batch_lm_nees": sc["batch_landmark_nees"],
        "pose_nees": sc["pose_nees_mean"],
        "batch_pose_nees": run["batch_pose_nees"],
        "final_angle": sc["final_angle"],
        "lm_offset_rms": sc["landmark_offset_rms"],
        "lm_offset_rms_aligned": sc["landmark_offset_rms_aligned"],
    }
    for name in RESIDUALS:
        out[name] = float(f[name].max())
        out[f"{name}_closure"] = window_max(f["step"], f[name], k1, k1 + closure)
        out[f"{name}_after"] = window_max(f["step"], f[name], k1 + closure, end)
    a = run["gauge"]
    before, at_end_of_closure = angle_at(run, k1 - 1), angle_at(run, k1 + closure - 1)
    out["gauge_before"] = before
    out["gauge_closure"] = at_end_of_closure
    out["gauge_final"] = float(a[-1])
    out["gauge_max_abs"] = float(np.abs(a).max())
    steps = run["gauge_step"]
    da = np.abs(np.diff(a, prepend=0.0))
    total = float(da.sum())
    in_closure = float(da[(steps >= k1) & (steps < k1 + closure)].sum())
    out["variation_total"] = total
    out["variation_closure_share"] = in_closure / total if total > 0 else float("nan")
    return out


def bootstrap_ci(
    x: np.ndarray, stat: Any = np.mean, n: int = 20000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap 95% CI of ``stat`` over the rows of ``x`` (``rng`` seeded)."""
    x = np.asarray(x)
    idx = np.random.default_rng(seed).integers(0, len(x), size=(n, len(x)))
    vals = np.array([stat(x[i]) for i in idx]) if stat is not np.mean else x[idx].mean(axis=1)
    lo, hi = np.percentile(vals, [2.5, 97.5])
    return float(lo), float(hi)


def paired(default: np.ndarray, one: np.ndarray) -> dict[str, float]:
    """``one`` against ``default`` per seed: seeds lower, median ratio, mean difference and
    its bootstrap CI, Wilcoxon signed-rank p (two-sided)."""
    d = np.asarray(one, float) - np.asarray(default, float)
    lo, hi = bootstrap_ci(d)
    ratio = np.asarray(one, float) / np.asarray(default, float)
    return {
        "lower": int(np.sum(d < 0)),
        "n": len(d),
        "median_ratio": float(np.median(ratio)),
        "mean_default": float(np.mean(default)),
        "mean_one": float(np.mean(one)),
        "diff": float(d.mean()),
        "lo": lo,
        "hi": hi,
        "wilcoxon_p": float(scipy.stats.wilcoxon(d).pvalue) if np.any(d != 0) else 1.0,
    }


def spearman_ci(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """Spearman's rho, its p, and a bootstrap 95% CI over pairs."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    r = scipy.stats.spearmanr(x, y)
    xy = np.column_stack([x, y])
    lo, hi = bootstrap_ci(xy, lambda m: scipy.stats.spearmanr(m[:, 0], m[:, 1])[0], n=2000)
    return float(r[0]), float(r[1]), lo, hi


def interval_pairs(run: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per interval between two re-solves: the predicted change of the gauge turn (minus the
    folds' summed ``shift_gauge``), the measured change, and the interval's end step."""
    f, steps, a = run["folds"], run["gauge_step"], run["gauge"]
    pred, meas, ends = [], [], []
    for i in range(1, len(steps)):
        sel = (f["step"] > steps[i - 1]) & (f["step"] <= steps[i])
        if not sel.any():
            continue
        pred.append(-float(np.sum(f["shift_gauge"][sel])))
        meas.append(float(a[i] - a[i - 1]))
        ends.append(int(steps[i]))
    return np.array(pred), np.array(meas), np.array(ends)


def _fmt_paired(label: str, p: dict[str, float]) -> str:
    return (
        f"| {label} | {p['mean_default']:.4g} | {p['mean_one']:.4g} | {p['lower']} of {p['n']} |"
        f" {p['median_ratio']:.3f} | {p['diff']:+.4g} [{p['lo']:+.4g}, {p['hi']:+.4g}] |"
        f" {p['wilcoxon_p']:.2g} |"
    )


def recorded(folder: str) -> dict[int, dict[str, float]]:
    """inv's per-run numbers of a recorded study's ``runs/``."""
    out = {}
    for p in sorted(Path(folder).glob("run_*.json")):
        r = json.loads(p.read_text())
        out[r["seed"]] = r["estimators"]["inv"]
    return out


def main() -> None:  # noqa: C901 - a report's one sequence
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("default_dir")
    parser.add_argument("one_dir")
    parser.add_argument("--recorded-default", default=None)
    parser.add_argument("--recorded-one", default=None)
    parser.add_argument(
        "--closure", type=int, default=50, help="steps from k1 that are the closure"
    )
    parser.add_argument("--table", default=None, help="write the per-seed table (markdown)")
    args = parser.parse_args()
    runs10, runs1 = load_dir(args.default_dir), load_dir(args.one_dir)
    seeds = sorted(set(runs10) & set(runs1))
    r10 = [seed_row(runs10[s], args.closure) for s in seeds]
    r1 = [seed_row(runs1[s], args.closure) for s in seeds]

    def col(rows: list[dict[str, float]], key: str) -> np.ndarray:
        return np.array([r[key] for r in rows], dtype=float)

    print(f"{len(seeds)} seeds ({seeds[0]}-{seeds[-1]}), closure window {args.closure} steps")
    for label, rows, folder in (
        ("default", r10, args.recorded_default),
        ("--iterations 1", r1, args.recorded_one),
    ):
        if folder:
            rec = recorded(folder)
            common = [r for r in rows if r["seed"] in rec]
            dl = [abs(r["lm_nees"] - rec[r["seed"]]["landmark_nees_mean"]) for r in common]
            dp = [abs(r["pose_nees"] - rec[r["seed"]]["pose_nees_mean"]) for r in common]
            print(
                f"reproduction, {label}: {len(common)} seeds of {folder}; largest |difference| "
                f"landmark NEES {max(dl):.3g}, pose NEES {max(dp):.3g}"
            )
    b = col(r10, "batch_lm_nees")
    print(
        f"landmark NEES mean: batch MAP {b.mean():.4f}; inv default "
        f"{col(r10, 'lm_nees').mean():.4f}"
        f" (ratio {col(r10, 'lm_nees').mean() / b.mean():.3f}), one iteration "
        f"{col(r1, 'lm_nees').mean():.4f} (ratio {col(r1, 'lm_nees').mean() / b.mean():.3f})"
    )

    print("\n(a) largest fold residual, one iteration against the default (paired over seeds)")
    print("| residual | default mean | 1 iteration mean | seeds lower | median ratio |"
          " mean difference [95% CI] | Wilcoxon p |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for part, label in (("", "run"), ("_closure", "first closure"), ("_after", "after it")):
        for name in RESIDUALS:
            key = name + part
            print(_fmt_paired(f"{name} ({label})", paired(col(r10, key), col(r1, key))))
    for key, label in (
        ("gauge_max_abs", "largest |gauge turn| (rad)"),
        ("lm_nees", "landmark NEES"),
        ("lm_nees_aligned", "landmark NEES after the rigid fit"),
        ("pose_nees", "pose NEES"),
        ("lm_offset_rms", "landmark RMS offset from the batch MAP (m)"),
        ("lm_offset_rms_aligned", "the same after the rigid fit (m)"),
    ):
        print(_fmt_paired(label, paired(col(r10, key), col(r1, key))))
    fa10, fa1 = np.abs(col(r10, "final_angle")), np.abs(col(r1, "final_angle"))
    print(_fmt_paired("|final angle| (rad), tracks onto batch", paired(fa10, fa1)))

    print("\n(b) per seed: change of landmark NEES against change of |final angle| (1 - default)")
    dn = col(r1, "lm_nees") - col(r10, "lm_nees")
    da = fa1 - fa10
    rho, p, lo, hi = spearman_ci(da, dn)
    fit = scipy.stats.linregress(da, dn)
    print(
        f"  Spearman {rho:+.3f} (p {p:.2g}, bootstrap CI [{lo:+.3f}, {hi:+.3f}]); Pearson "
        f"{fit.rvalue:+.3f}; slope {fit.slope:.4g} per rad (R^2 {fit.rvalue**2:.3f})"
    )
    d_off = col(r1, "lm_offset_rms") - col(r10, "lm_offset_rms")
    rho, p, lo, hi = spearman_ci(d_off, dn)
    fit = scipy.stats.linregress(d_off, dn)
    print(
        f"  against the change of the landmarks' RMS offset from the batch MAP's: Spearman "
        f"{rho:+.3f} (p {p:.2g}, [{lo:+.3f}, {hi:+.3f}]); Pearson {fit.rvalue:+.3f}"
    )
    dal = col(r1, "lm_nees_aligned") - col(r10, "lm_nees_aligned")
    print(
        f"  share of the mean landmark-NEES change left after the rigid fit: "
        f"{dal.mean():+.4f} of {dn.mean():+.4f}"
    )
    for key in ("rho_max", "delta_max", "heading_max"):
        d_res = col(r1, key) - col(r10, key)
        rr = scipy.stats.spearmanr(d_res, dn)
        print(f"  landmark-NEES change against the change of {key}: Spearman {rr[0]:+.3f} "
              f"(p {rr[1]:.2g})")  # fmt: skip
    for key in ("rho_max_closure", "delta_max_closure", "heading_max_closure"):
        d_res = col(r1, key) - col(r10, key)
        rr = scipy.stats.spearmanr(d_res, da)
        print(f"  |final angle| change against the change of {key}: Spearman {rr[0]:+.3f} "
              f"(p {rr[1]:.2g})")  # fmt: skip
    for rows, label in ((r10, "default"), (r1, "--iterations 1")):
        turn = np.abs(col(rows, "gauge_closure") - col(rows, "gauge_before"))
        cells = []
        for key in ("rho_max_closure", "delta_max_closure", "heading_max_closure"):
            rr = scipy.stats.spearmanr(col(rows, key), turn)
            rf = scipy.stats.spearmanr(col(rows, key), np.abs(col(rows, "final_angle")))
            cells.append(f"{key} {rr[0]:+.3f} (p {rr[1]:.2g}) / {rf[0]:+.3f} (p {rf[1]:.2g})")
        print(
            f"  {label}: Spearman of the turn across the closure / |final angle| with "
            + "; ".join(cells)
        )

    print("\n(c) default: landmark-NEES excess over the batch MAP against")
    for rows, label in ((r10, "default"), (r1, "--iterations 1")):
        excess = col(rows, "lm_nees") - col(rows, "batch_lm_nees")
        cells = []
        for key in (*RESIDUALS, "rho_max_closure", "delta_max_closure", "heading_max_closure"):
            rho, p, lo, hi = spearman_ci(col(rows, key), excess)
            cells.append(f"{key} {rho:+.3f} [{lo:+.2f}, {hi:+.2f}] (p {p:.2g})")
        for key, x in (
            ("landmark RMS offset from the batch MAP", col(rows, "lm_offset_rms")),
            ("|final angle|", np.abs(col(rows, "final_angle"))),
            ("max |gauge turn|", col(rows, "gauge_max_abs")),
        ):
            rho, p, lo, hi = spearman_ci(x, excess)
            cells.append(f"{key} {rho:+.3f} [{lo:+.2f}, {hi:+.2f}] (p {p:.2g})")
        ex_al = col(rows, "lm_nees_aligned") - col(rows, "batch_lm_nees")
        print(
            f"  {label}: excess mean {excess.mean():+.3f}, after the rigid fit {ex_al.mean():+.3f}"
        )
        for c in cells:
            print(f"    Spearman with {c}")

    print("\n(d) where the gauge turn is made (medians over seeds)")
    print("| setting | |turn| before k1 | |change across the closure| | |change after it| |"
          " |final| | closure share of the total variation | total variation |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for rows, label in ((r10, "default"), (r1, "--iterations 1")):
        before, at, final = (col(rows, k) for k in ("gauge_before", "gauge_closure", "gauge_final"))
        print(
            f"| {label} | {np.median(np.abs(before)) * 1e3:.2f} mrad |"
            f" {np.median(np.abs(at - before)) * 1e3:.2f} mrad |"
            f" {np.median(np.abs(final - at)) * 1e3:.2f} mrad |"
            f" {np.median(np.abs(final)) * 1e3:.2f} mrad |"
            f" {np.nanmedian(col(rows, 'variation_closure_share')):.2f} |"
            f" {np.median(col(rows, 'variation_total')) * 1e3:.1f} mrad |"
        )
    marks = (150, 199, 249, 299, 399, 499, 599, 799, 999)
    print("  median |gauge turn| (mrad) at steps " + ", ".join(map(str, marks)) + "; step of the"
          " largest |gauge turn| (median, quartiles) and its median offset from k1")  # fmt: skip
    for runs, rows, label in ((runs10, r10, "default"), (runs1, r1, "--iterations 1")):
        at_marks = np.array([[angle_at(runs[s], k) for k in marks] for s in seeds])
        k_max = np.array(
            [runs[s]["gauge_step"][np.argmax(np.abs(runs[s]["gauge"]))] for s in seeds]
        )
        print(
            f"  {label}: "
            + " ".join(f"{v:.2f}" for v in np.median(np.abs(at_marks), axis=0) * 1e3)
            + f"; largest at step {np.median(k_max):.0f} ({np.percentile(k_max, 25):.0f}-"
            f"{np.percentile(k_max, 75):.0f}), {np.median(k_max - col(rows, 'k1')):+.0f} from k1"
        )
    for rows, label in ((r10, "default"), (r1, "--iterations 1")):
        before, at, final = (col(rows, k) for k in ("gauge_before", "gauge_closure", "gauge_final"))
        r_c = scipy.stats.spearmanr(np.abs(at - before), np.abs(final))
        r_a = scipy.stats.spearmanr(np.abs(final - at), np.abs(final))
        print(f"  {label}: Spearman of |final| with |change across the closure| {r_c[0]:+.3f}, "
              f"with |change after it| {r_a[0]:+.3f}")  # fmt: skip

    print("\n(3) predicted turn of the fold shift against the measured change, per interval")
    for runs, label in ((runs10, "default"), (runs1, "--iterations 1")):
        P, M, closure_P, closure_M = [], [], [], []
        n_seeds = 0
        for s in seeds:
            run = runs[s]
            if np.isnan(run["folds"]["shift_gauge"]).all():
                continue
            n_seeds += 1
            pr, me, ends = interval_pairs(run)
            k1 = seed_row(run, args.closure)["k1"]
            P.append(pr)
            M.append(me)
            sel = (ends >= k1) & (ends < k1 + args.closure)
            closure_P.append(pr[sel].sum())
            closure_M.append(me[sel].sum())
        if not n_seeds:
            print(f"  {label}: no seed with shift_gauge")
            continue
        P, M = np.concatenate(P), np.concatenate(M)
        ok = np.isfinite(P)
        fit = scipy.stats.linregress(P[ok], M[ok])
        sr = scipy.stats.spearmanr(P[ok], M[ok])
        print(
            f"  {label}: {n_seeds} seeds, {ok.sum()} intervals: Pearson {fit.rvalue:+.3f}, "
            f"Spearman {sr[0]:+.3f}, slope {fit.slope:+.3g}; |predicted| median "
            f"{np.median(np.abs(P[ok])) * 1e3:.3f} mrad, |measured| median "
            f"{np.median(np.abs(M[ok])) * 1e3:.3f} mrad"
        )
        cp, cm = np.array(closure_P), np.array(closure_M)
        fit = scipy.stats.linregress(cp, cm)
        sr = scipy.stats.spearmanr(cp, cm)
        print(
            f"    summed over the closure window, per seed: Pearson {fit.rvalue:+.3f}, Spearman "
            f"{sr[0]:+.3f} (p {sr[1]:.2g}), same sign {int(np.sum(np.sign(cp) == np.sign(cm)))}"
            f" of {len(cp)}, slope "
            f"{fit.slope:+.3g}; median |predicted| {np.median(np.abs(cp)) * 1e3:.2f} mrad, "
            f"|measured| {np.median(np.abs(cm)) * 1e3:.2f} mrad"
        )

    if args.table:
        keys = ("lm_nees", "lm_nees_aligned", "batch_lm_nees", "pose_nees", "final_angle",
                "rho_max", "delta_max", "heading_max", "gauge_before", "gauge_closure",
                "gauge_final", "k1")  # fmt: skip
        lines = ["| seed | " + " | ".join(f"{k} (10 / 1)" for k in keys) + " |",
                 "|---" * (len(keys) + 1) + "|"]  # fmt: skip
        for a10, a1 in zip(r10, r1, strict=True):
            lines.append(
                f"| {a10['seed']} | "
                + " | ".join(f"{a10[k]:.4g} / {a1[k]:.4g}" for k in keys)
                + " |"
            )
        Path(args.table).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
