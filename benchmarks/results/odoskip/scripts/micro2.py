import timeit, operator
from itertools import compress
from capture import capture
from swf_gtsam.window import admission
from swf_gtsam.window.layout import StateLayout
s, inputs, k = capture()
st = s._state; kept = s._kept
a, kw = inputs[k]
work = st.begin()
factors = admission.parse_factors(a[0]); values = admission.parse_values(a[1])
admission.admit(work, factors, values, admission.parse_timestamps(a[2] if len(a) > 2 else kw.get("timestamps")), (), timestamps_required=False)
lay = kept.layout; added = max(values)
def t(name, f, n=5000):
    best = min(timeit.repeat(f, number=n, repeat=7)) / n
    print(f"{name:40s} {1e6*best:7.2f} us")
kinds, map_keys, held = work.kinds, work.map_keys, work.held_out
keys = lay.keys
print(len(keys), len(kinds), len(map_keys), len(held))
t("poses_lead", lambda: lay.poses_lead)
t("set(keys)", lambda: set(keys))
present = set(keys)
t("difference(kinds)", lambda: present.difference(kinds))
t("& map", lambda: present & map_keys)
gone = present.difference(kinds) | (present & map_keys)
print(gone)
t("keep", lambda: list(map(operator.not_, map(gone.__contains__, keys))))
nk = keys[1:]
t("new layout", lambda: StateLayout(nk, tuple(map(kinds.__getitem__, nk))))
order = work.pose_order
t("order", lambda: (order[added], added) <= (order[keys[5]], keys[5]))
t("len check", lambda: len(kinds) - len(map_keys) - len(held))
t("whole", lambda: work.solve_layout_after(lay, added))
t("scan", lambda: work._solve_layout_after_scan(lay, added))
n_poses = lay.poses_lead
print("n_poses", n_poses)
def body1():
    present = set(keys)
    gone = present.difference(kinds)
    gone |= present & map_keys
    return gone
t("body1", body1)
def body2():
    keep = list(map(operator.not_, map(gone.__contains__, keys)))
    poses = list(compress(keys[:n_poses], keep[:n_poses]))
    pose_rows = list(compress(range(n_poses), keep[:n_poses]))
    others = list(compress(keys[n_poses:], keep[n_poses:]))
    other_rows = list(compress(range(n_poses, len(keys)), keep[n_poses:]))
    return poses, pose_rows, others, other_rows
t("body2", body2)
poses, pose_rows, others, other_rows = body2()
def body3():
    new_keys = (*poses, added, *others)
    layout = StateLayout(new_keys, tuple(map(kinds.__getitem__, new_keys)))
    return layout, [*pose_rows, -1, *other_rows]
t("body3", body3)
