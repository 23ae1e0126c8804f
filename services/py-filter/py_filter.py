#!/usr/bin/env python3
"""A 6-state multiplicative EKF (attitude error + gyro bias) as a padstream plug-in filter.

`padstream launch` runs it in place of the `ekf` node; the bus side is padstream_bus.py.

It mirrors padstream's Rust EKF6 (src/estimators/ekf.rs, model.rs; algorithms.md §4) operation
for operation, so the two agree to round-off: that agreement is how this filter is tested, and
the reason for some choices below that a fresh Python filter would not make.

Quaternions are [x, y, z, w], scalar last, A(q) inertial -> body. Shuster's product p ⊗ q is the
Hamilton product q·p of the same numbers (src/attitude.rs); `hamilton` is nalgebra's term for
term, so the arithmetic rounds as the Rust does.
"""

import math, os, sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import padstream_bus as pb  # noqa: E402

I3 = np.eye(3)


def hamilton(a, b):
    """nalgebra's product a·b of [x, y, z, w] quaternions, i.e. Shuster's b ⊗ a."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def normalize(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return tuple(c / n for c in q)


def rotq(phi):
    """exp([φ/2, 0]), rounded as nalgebra's from_scaled_axis (identity below ε, not a series)."""
    v = [c / 2.0 for c in phi]
    nn = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if nn <= pb.EPS * pb.EPS:
        return (0.0, 0.0, 0.0, 1.0)
    n = math.sqrt(nn)
    s = math.sin(n) / n
    return (v[0] * s, v[1] * s, v[2] * s, math.cos(n))


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def sym(m):
    # The Rust symmetrises after each step; skipping it drifts the two apart by round-off.
    return (m + m.T) * 0.5


class Mekf6:
    """State: q̂ (inertial -> body), gyro bias b̂ (rad/s); covariance of [δθ (rad, body), δb]
    kept as the blocks Paa, Pab, Pbb, as ekf.rs `Ekf<3>` does (its rounding, not a 6x6's)."""

    def __init__(self, tuning):
        sb, arw, rrw = tuning.need("initial_bias_sigma", "angle_random_walk", "rate_random_walk")
        self.sv2, self.su2, self.bias_var = arw * arw, rrw * rrw, sb * sb
        self.sigma0 = tuning.initial_attitude_sigma
        self.q = None   # no attitude until the first valid star frame

    def update(self, p, sigma):
        """A star attitude p with 1-sigma per body axis: H = [I 0], R = diag(σ²)."""
        if self.q is None:
            # The first frame is the attitude: P0 = diag(σ², σ_b0²), σ the frame's unless tuned.
            s = sigma if self.sigma0 is None else np.full(3, self.sigma0)
            self.q, self.bias = p, np.zeros(3)
            self.paa, self.pab, self.pbb = np.diag(s * s), np.zeros((3, 3)), np.diag(np.full(3, self.bias_var))
            return
        qc = (-self.q[0], -self.q[1], -self.q[2], self.q[3])
        z = 2.0 * np.array(pb.canonical(hamilton(qc, p))[:3])   # 2 vec(p ⊗ q̂⁻¹), shortest way round
        r = np.diag(sigma * sigma)
        s = self.paa + r
        np.linalg.cholesky(s)   # the Rust fails on an S that is not positive definite: so do we
        ka, kb = np.linalg.solve(s, self.paa).T, np.linalg.solve(s, self.pab).T
        dtheta, db = ka @ z, kb @ z
        # Joseph form, block by block: it stays positive definite where (I − KH)P would not.
        i_ka, paa, pab, pbb = I3 - ka, self.paa, self.pab, self.pbb
        kb_pab = kb @ pab
        self.paa = sym(i_ka @ paa @ i_ka.T + ka @ r @ ka.T)
        self.pab = i_ka @ pab - i_ka @ paa @ kb.T + ka @ r @ kb.T
        self.pbb = sym(pbb + kb @ paa @ kb.T - kb_pab - kb_pab.T + kb @ r @ kb.T)
        # Multiplicative reset: δθ moves into q̂ (back to 0); P is kept, as the Rust keeps it
        # (the reset changes it only to second order).
        dx, dy, dz = dtheta.tolist()
        self.q = hamilton(self.q, normalize((0.5 * dx, 0.5 * dy, 0.5 * dz, 1.0)))
        self.bias = self.bias + db

    def propagate(self, rate, dt):
        """q̂ ← rotq(ω̂Δt) ⊗ q̂ and P ← Φ P Φᵀ + Qd over dt s, ω̂ = rate − b̂ (model.rs)."""
        if self.q is None:
            return
        w = rate - self.bias
        a = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * dt
        # Φ in closed form needs sin a/a, (1 − cos a)/a², (a − sin a)/a³: their series below
        # 1e-3 rad, where the closed forms cancel catastrophically (and at the Rust's threshold).
        if a < 1e-3:
            a2 = a * a
            s1, s2, s3 = 1.0 - a2 / 6.0 + a2 * a2 / 120.0, 0.5 - a2 / 24.0 + a2 * a2 / 720.0, \
                1.0 / 6.0 - a2 / 120.0 + a2 * a2 / 5040.0
        else:
            half = math.sin(0.5 * a)   # 1 − cos a = 2 sin²(a/2), without the cancellation
            s1, s2, s3 = math.sin(a) / a, 2.0 * half * half / (a * a), (a - math.sin(a)) / (a * a * a)
        wx = skew(w)
        wx2 = wx @ wx
        phi11 = I3 - wx * (dt * s1) + wx2 * (dt * dt * s2)
        phi12 = -(I3 * dt - wx * (dt * dt * s2) + wx2 * (dt * dt * dt * s3))
        # Farrenkopf's discrete Qd: (σv²Δt + σu²Δt³/3) I, −(σu²Δt²/2) I, σu²Δt I.
        qaa, qab, qbb = self.sv2 * dt + self.su2 * dt * dt * dt / 3.0, -0.5 * self.su2 * dt * dt, self.su2 * dt
        # Φ = [Φ11 Φ12; 0 I] applied by blocks, as model.rs does: a 6x6 product would round
        # differently (and do twice the work).
        x_aa = phi11 @ self.paa + phi12 @ self.pab.T
        x_ab = phi11 @ self.pab + phi12 @ self.pbb
        self.paa = sym(x_aa @ phi11.T + x_ab @ phi12.T + I3 * qaa)
        self.pab = x_ab + I3 * qab
        self.pbb = self.pbb + I3 * qbb
        self.q = normalize(hamilton(self.q, rotq((w * dt).tolist())))

    def estimate(self, t_ns, rate):
        """The state at epoch t_ns; the rate reported is the sample's, bias-corrected."""
        if self.q is None:
            return None
        return pb.Estimate(self.q, rate - self.bias, np.sqrt(np.maximum(np.diag(self.paa), 0.0)), self.bias)


def main():
    node = pb.FilterNode("py-filter", __doc__.split("\n")[0])
    # The tuning's calibration terms belong to the 15-state filter; refusing a 15-state run
    # beats quietly running a different filter than the launch file asks for.
    if node.launch.get("filter", {}).get("states", 15) != 6:
        raise SystemExit("py-filter: this is a 6-state filter: the launch file needs [filter] states = 6")
    node.run(Mekf6(node.tuning()))


if __name__ == "__main__":
    main()
