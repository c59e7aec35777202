"""Compare two results.json files number by number, ignoring timing fields (wall_time_s, step_*, cpu_*, peak_mem_mb, total_s) and the data path.

Usage: python benchmarks/compare_results.py BEFORE/results.json AFTER/results.json
"""
import json
import sys

TIMING = ('wall_time_s','total_s','peak_mem_mb')
def strip(o):
    if isinstance(o, dict):
        return {k: strip(v) for k, v in o.items() if not (k in TIMING or k.startswith('step_') or k.startswith('cpu_') or k in ('data_file',))}
    if isinstance(o, list):
        return [strip(v) for v in o]
    return o
def diff(a, b, path=""):
    out = []
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b: out.append(f"{path}/{k}: only in one")
            else: out += diff(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b): out.append(f"{path}: len {len(a)} vs {len(b)}")
        else:
            for i,(x,y) in enumerate(zip(a,b)): out += diff(x,y,f"{path}[{i}]")
    elif a != b and not (a != a and b != b):
        out.append(f"{path}: {a!r} vs {b!r}")
    return out
a = strip(json.load(open(sys.argv[1]))); b = strip(json.load(open(sys.argv[2])))
d = diff(a, b)
print(f"{sys.argv[1]} vs {sys.argv[2]}: {len(d)} differences"); print("\n".join(d[:20]))
