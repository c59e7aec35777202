from capture import capture
import swf_gtsam.window.layout as L
n = [0]; m = [0]
plain = L._KindData.__init__
def init(self, kinds):
    m[0] += 1; plain(self, kinds)
L._KindData.__init__ = init
orig = L._kind_data
def kd(kinds):
    n[0] += 1; return orig(kinds)
L._kind_data = kd
s, inputs, k = capture(3400)
print("kind data calls", n[0], "built", m[0], "cache", len(L._KIND_CACHE))
