import sys, cProfile, pstats
sys.path.insert(0, "/work/studies/s19/simbook/scripts")
from capture import capture, restore
from swf_gtsam.window import groups as G
calls, _, _ = capture()
def go():
    for _ in range(5):
        for c in calls[50:]:
            restore(c[3]); G.extend_groups(c[0], c[1], c[2])
go()
pr = cProfile.Profile(); pr.enable(); go(); pr.disable()
pstats.Stats(pr).sort_stats("tottime").print_stats(25)
