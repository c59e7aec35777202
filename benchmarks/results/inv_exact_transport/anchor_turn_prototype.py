"""Prototype: inv's prior with every position turned by the anchor's heading, exact Jacobian."""
import numpy as np
from swf_gtsam.geometry import rotation, wrap_angle
from swf_gtsam.window import invariant_kernels as kernels
from swf_gtsam.window.invariant import InvariantPrior, local_D_invariant, additive_D_invariant
from swf_gtsam.window.dense import scatter_add

_orig_delta = InvariantPrior._delta_flat
J = np.array([[0.0, -1.0], [1.0, 0.0]])

def delta(self, x):
    cols = self.columns
    if cols.anchor < 0 or not cols.pose.size:
        return _orig_delta(self, x)
    x_e = self._flat[0]
    dth = wrap_angle(x[cols.pose + 2] - x_e[cols.pose + 2])
    dth_a = wrap_angle(x[cols.anchor] - x_e[cols.anchor])
    return kernels.prior_difference(x, x_e, cols.pose, cols.point, cols.anchor,
                                    np.array(self.centre), wrap_angle(dth - dth_a))

def D_of(self, eps):
    cols = self.columns
    D = np.eye(cols.size)
    if cols.anchor < 0 or not cols.pose.size:
        return D
    C = rotation(-eps[cols.anchor])
    for o in cols.pose.tolist():
        D[o:o+2, o:o+2] = C
        lever = J @ eps[o:o+2]
        D[o:o+2, o+2] += lever
        D[o:o+2, cols.anchor] -= lever
    for o in cols.point.tolist():
        D[o:o+2, o:o+2] = C
    return D

def add(self, H, g, layout, x_hat):
    if not self.keys:
        return self.constant
    cols, x = self._in_layout(layout, x_hat)
    eps = self._delta_flat(x)
    D = D_of(self, eps)
    A = D.T @ self.information @ D
    scatter_add(H, g, cols, 0.5 * (A + A.T), D.T @ (self.gradient + self.information @ eps))
    return self._cost(eps)

def gdl(self, estimate):
    return D_of(self, self._delta_flat(self._stacked(estimate)))

def lin(self, x, *, local):
    eps = self._delta_flat(x)
    D = D_of(self, eps)
    grad = D.T @ (self.gradient + self.information @ eps)
    cost = self._cost(eps)
    if local:
        K_inv = np.linalg.inv(local_D_invariant(self.columns, x, np.array(self.centre)))
    else:
        K_inv = additive_D_invariant(self.columns, x, np.array(self.centre), inverse=True)
    A = K_inv.T @ D.T @ self.information @ D @ K_inv
    return 0.5 * (A + A.T), K_inv.T @ grad, cost

def install():
    InvariantPrior._delta_flat = delta
    InvariantPrior.add_invariant_to = add
    InvariantPrior.global_D_local = gdl
    InvariantPrior._linearize_flat = lin
