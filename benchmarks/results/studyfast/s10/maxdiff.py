"""Largest absolute and relative change of every number in results.json and the run files
(timing fields aside, as compare_results.py), per estimator. Usage: maxdiff.py BEFORE AFTER."""
import json, sys
from pathlib import Path
sys.path.insert(0, "/work/wt/studyfast/benchmarks")
from compare_results import _kept

def flat(x, path=""):
    if isinstance(x, dict):
        for k, v in x.items():
            if _kept(k):
                yield from flat(v, f"{path}/{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from flat(v, f"{path}[{i}]")
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield path, float(x)

def estimator(path):
    for name in ("batch", "std", "pl", "oc", "inv"):
        if f"/{name}/" in path + "/" or f"'{name}'" in path or f"/{name}[" in path or path.endswith(f"/{name}"):
            return name
    return "other"

a_dir, b_dir = Path(sys.argv[1]), Path(sys.argv[2])
for label, files in (("results.json", [Path("results.json")]), ("runs/*.json", sorted(p.relative_to(a_dir) for p in (a_dir / "runs").glob("*.json")))):
    worst = {}
    for f in files:
        a = dict(flat(json.loads((a_dir / f).read_text())))
        b = dict(flat(json.loads((b_dir / f).read_text())))
        assert a.keys() == b.keys(), f
        for p, x in a.items():
            y = b[p]
            if x == y or (x != x and y != y):
                continue
            d = abs(y - x); r = d / max(abs(x), 1e-300)
            e = estimator(p)
            w = worst.setdefault(e, [0.0, "", 0.0, ""])
            if d > w[0]: w[0], w[1] = d, f"{f}{p}"
            if r > w[2]: w[2], w[3] = r, f"{f}{p}"
    print(f"{label}:")
    for e, (d, pd, r, pr) in sorted(worst.items()):
        print(f"  {e}: max abs {d:.3g} ({pd}); max rel {r:.3g} ({pr})")
