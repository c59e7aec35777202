"""Side by side: the phase tables of profile_update.py outputs (main_r, branch_r, ...)."""
import re, sys
def table(path):
    rows, head = {}, None
    text = open(path).read()
    head = re.search(r"update median ([\d.]+)", text).group(1)
    part = text.split("Phase timers")[1].split("cProfile")[0]
    for line in part.splitlines():
        m = re.match(r"\| `(.+?)` \| ([\d.]+) \|", line)
        if m:
            rows[m.group(1)] = float(m.group(2))
    return head, rows
cols = [(p.split("/")[-2], *table(p)) for p in sys.argv[1:]]
print("| phase (ms / step, timers) | " + " | ".join(c[0] for c in cols) + " |")
print("|---|" + "---|" * len(cols))
print("| update median, untimed replays | " + " | ".join(c[1] for c in cols) + " |")
for name in cols[0][2]:
    print(f"| `{name}` | " + " | ".join(f"{c[2].get(name, float('nan')):.3f}" for c in cols) + " |")
