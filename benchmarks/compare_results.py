"""Compare two ``results.json`` files number by number, timing fields aside.

Ignored: ``wall_time_s``, ``warm_up_s``, ``total_s``, ``peak_mem_mb``, every ``step_*`` and
``cpu_*`` field, and ``data_file`` (a path). NaN equals NaN.

Usage: ``python benchmarks/compare_results.py BEFORE/results.json AFTER/results.json``
(exit code 1 if any number differs).
"""

from __future__ import annotations

import json
import sys
from typing import Any

IGNORED = ("wall_time_s", "warm_up_s", "total_s", "peak_mem_mb", "data_file")


def _kept(key: str) -> bool:
    return key not in IGNORED and not key.startswith(("step_", "cpu_"))


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Where ``a`` and ``b`` differ (paths), ignoring the timing fields."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if not _kept(k):
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in one")
            else:
                out += differences(a[k], b[k], f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} vs {len(b)}"]
        pairs = enumerate(zip(a, b, strict=True))
        return [d for i, (x, y) in pairs for d in differences(x, y, f"{path}[{i}]")]
    if a != b and not (a != a and b != b):  # NaN == NaN
        return [f"{path}: {a!r} vs {b!r}"]
    return []


def main(argv: list[str]) -> int:
    """Print the number of differences and the first 20."""
    with open(argv[0]) as fa, open(argv[1]) as fb:
        found = differences(json.load(fa), json.load(fb))
    print(f"{argv[0]} vs {argv[1]}: {len(found)} differences")
    print("\n".join(found[:20]))
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
