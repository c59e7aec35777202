"""One row per bench_lockstep.py output: CPU medians (ms) and OC / peer ratios (CPU, wall).

Usage: python lockstep_table.py LABEL=DIR [...]  (DIR holds lockstep.json)
"""
import json
import sys
from pathlib import Path

print("| run | OC | std | iFLS | iSAM2 | OC / iFLS (CPU) | OC / iFLS (wall) | OC last/first 10% |")
print("|---|---|---|---|---|---|---|---|")
for arg in sys.argv[1:]:
    lab, d = arg.split("=", 1)
    r = json.loads((Path(d) / "lockstep.json").read_text())
    cpu, wall = r["cpu_scores"], r["scores"]
    fls = next(n for n in cpu if n.startswith("gtsam_incremental_fls"))
    ms = lambda s, n: f"{1e3 * s[n]['median_s']:.3f}" if n in s else "-"  # noqa: E731
    g = cpu["oc"]["last10_median_s"] / cpu["oc"]["first10_median_s"]
    print(f"| {lab} | {ms(cpu, 'oc')} | {ms(cpu, 'std')} | {ms(cpu, fls)} | {ms(cpu, 'isam2')} "
          f"| **{cpu['oc']['median_s'] / cpu[fls]['median_s']:.2f}** "
          f"| {wall['oc']['median_s'] / wall[fls]['median_s']:.2f} | {g:.2f} |")
