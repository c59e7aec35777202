"""Write a study's files: ``results.json``, ``table1.md`` and the figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from swf_gtsam.experiments.files import write_json
from swf_gtsam.plotting import save_fig1
from swf_gtsam.report import PAPER_TABLE1, table1_markdown

__all__ = ["SIMULATION_FILES", "simulation_title", "write_simulation_outputs"]

#: The files ``write_simulation_outputs`` writes (checked before a study starts).
SIMULATION_FILES = ("results.json", "table1.md", "fig1_nees.png", "fig1_rmse.png")


def simulation_title(config: dict[str, Any]) -> str:
    """The figures' title: scenario, runs, seeds and the window rule of a study's config."""
    sim, window = config["simulation"], config["window"]
    runs, seed = int(config["runs"]), int(config["seed"])
    seeds = f"seed {seed}" if runs == 1 else f"seeds {seed}..{seed + runs - 1}"
    return (
        f"Simulation ({sim.get('measurement_kind', 'bearing')}, {sim['n_steps']} steps): "
        f"{runs} runs, {seeds}; rule {window.get('old_landmark_rule', 'with_prior')}, "
        f"solver {window.get('solver', 'gn')}"
    )


#: Below this many runs the table says that its numbers are noisy.
FEW_RUNS = 10


def _few_runs_note(runs: int) -> str:
    if runs >= FEW_RUNS:
        return ""
    return (
        f"With {runs} run{'s' if runs > 1 else ''} these numbers are noisy (see the wide NEES "
        "bands); the paper's 50-run study (`--runs 50`, its table in the README) is the "
        "reference.\n\n"
    )


def _guard_note(config: dict[str, Any], estimators: dict[str, Any]) -> str:
    """With the runaway guard on: that it was, and how often it fired per window policy."""
    if not config["window"].get("runaway_guard"):
        return ""
    fired = ", ".join(
        f"{name} {entry.get('runaway_drops', 0)} ({entry.get('runs_with_runaway_drops', 0)} runs)"
        for name, entry in estimators.items()
        if name != "batch"
    )
    return f"Runaway guard on; landmarks dropped: {fired}.\n\n"


def _warm_up_text(results: dict[str, Any]) -> str:
    warm = results.get("warm_up_s")
    return "" if warm is None else f" (after a {warm:.1f} s warm-up, not counted)"


def write_simulation_outputs(results: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """``results.json``, ``table1.md``, ``fig1_nees.png``, ``fig1_rmse.png`` in ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_json(results, out / "results.json")]
    est = results["estimators"]
    cfg = results["config"]
    header = (
        f"# Table I: {cfg['runs']} run{'s' if int(cfg['runs']) > 1 else ''}, seed {cfg['seed']}, "
        f"old-landmark rule `{cfg['window']['old_landmark_rule']}`\n\n"
        f"Mean visible landmarks per step: {results['mean_visible']:.2f}. "
        f"Identical windows across policies: {results['identical_windows']}. "
        f"Wall time: {results['wall_time_s']:.1f} s{_warm_up_text(results)}.\n\n"
        f"{_guard_note(cfg, est)}"
        f"{_few_runs_note(int(cfg['runs']))}"
    )
    comps = results.get("comparisons", {})
    lines = [
        "",
        "Paired bootstrap 95% intervals of per-run mean differences:",
        "",
        "| difference | mean | 95% CI |",
        "|---|---|---|",
    ]
    for name, c in comps.items():
        lines.append(f"| {name} | {c['mean_diff']:.4g} | [{c['lo']:.4g}, {c['hi']:.4g}] |")
    table = table1_markdown(est, PAPER_TABLE1, n_runs=int(cfg["runs"]))
    (out / "table1.md").write_text(header + table + "\n".join(lines) + "\n")
    paths.append(out / "table1.md")
    any_series = next(iter(est.values()))["pose_nees_series"]
    fig = {
        "steps": np.arange(len(any_series)),
        "pose_nees": {k: v["pose_nees_series"] for k, v in est.items()},
        "pose_position_rmse": {k: v["pose_position_rmse_series"] for k, v in est.items()},
        "pose_heading_rmse": {k: v["pose_heading_rmse_series"] for k, v in est.items()},
        "nees_bounds": results["nees_bounds"]["pose"],
        "n_runs": int(cfg["runs"]),
    }
    paths.extend(save_fig1(fig, out, title=simulation_title(cfg)))
    return paths
