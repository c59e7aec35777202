from capture import capture
import swf_gtsam.window.marginal_prior as MP
calls = [0]; miss = [0]
plain = MP.flat_index
def fi(c):
    miss[0] += 1; return plain(c)
MP.flat_index = fi
orig = MP._flat_index_of
def of(k):
    calls[0] += 1; return orig(k)
MP._flat_index_of = of
s, inputs, k = capture(3400)
print("calls", calls[0], "misses", miss[0], "cache", len(MP._FLAT_CACHE))
