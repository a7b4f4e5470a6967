"""Independent NumPy reference of the improved Mahony filter and the 12-state
EKF, written from the paper's equations (Li, Cai, Zhao, Liu 2020) and the
design notes in ironcal's docs/design.md — not a wrapper of the C++ code. Each step
names the equation it implements. Slow (pure Python per sample): for
cross-checking short logs.

Same names as the C++ classes: MahonyFilter, MagEkf, Calibrator; configs are
the bound ``ironcal.MahonyConfig`` / ``EkfConfig`` / ``CalibratorConfig``
(or anything with the same attributes).
"""
from __future__ import annotations

import math

import numpy as np

G = 9.80665          # standard gravity, m/s² (ISO 80000-3)
STATE_DIM = 12       # x = [Bc (3), W11 W22 W33 W12 W13 W23 (6), V (3)]  (paper eq. 11)
RATE_TIME_CONSTANT = 0.05  # s, averaging time of the rotation rate that weighs a reading (MagEkf)
IBC, IW, IV = 0, 3, 9


# ---- rotations (quaternions scalar first, Hamilton) -------------------------
def qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def qconj(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def qexp(phi):
    """q = exp(φ/2): rotation by |φ| about φ/|φ|."""
    th = np.linalg.norm(phi)
    k = 0.5 - th * th / 48.0 if th < 1e-8 else math.sin(0.5 * th) / th
    q = np.array([math.cos(0.5 * th), *(k * phi)])
    return q / np.linalg.norm(q)


def qlog(q):
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    s = np.linalg.norm(q[1:])
    if s < 1e-12:
        return 2.0 * q[1:] / q[0]
    return 2.0 * math.atan2(s, q[0]) / s * q[1:]


def qrot(q, v):
    """R(q)·v."""
    return qmul(qmul(q, np.array([0.0, *v])), qconj(q))[1:]


def qmat(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def q_from_two_vectors(a, b):
    """Shortest rotation taking direction a onto direction b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    c = np.dot(a, b)
    if c < -1 + 1e-12:  # opposite: any perpendicular axis
        axis = np.cross(a, [1.0, 0, 0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return np.array([0.0, *axis])
    q = np.array([1.0 + c, *np.cross(a, b)])
    return q / np.linalg.norm(q)


def soft_iron_matrix(w):
    """W from [W11 W22 W33 W12 W13 W23]."""
    return np.array([[w[0], w[3], w[4]], [w[3], w[1], w[5]], [w[4], w[5], w[2]]])


def soft_iron_params(W):
    return np.array([W[0, 0], W[1, 1], W[2, 2], W[0, 1], W[0, 2], W[1, 2]])


def J_Bp_w(Bc):
    """∂(W·Bc)/∂[W11 W22 W33 W12 W13 W23]  (paper eq. 16)."""
    x, y, z = Bc
    return np.array([[x, 0, 0, y, z, 0], [0, y, 0, x, 0, z], [0, 0, z, 0, x, y]])


def H_matrix(Bc, w):
    """H = ∂(W·Bc + V)/∂x = [W, ∂(W·Bc)/∂w, I]  (paper eq. 14, 16)."""
    return np.hstack([soft_iron_matrix(w), J_Bp_w(Bc), np.eye(3)])


# ---- improved Mahony filter (paper §3) --------------------------------------
class MahonyFilter:
    def __init__(self, config):
        self.c = config
        self.q = np.array([1.0, 0, 0, 0])
        self.omega = np.zeros(3)
        self.e_int = np.zeros(3)
        self.t = 0.0
        self.initialized = False
        self.init_count = 0
        self.acc_sum = np.zeros(3)
        self.reinit_count = 0
        self.q_gyro = np.array([1.0, 0, 0, 0])   # measured rotation: gyro − bias, no corrections
        self.omega_gyro = np.zeros(3)
        self.bias = np.zeros(3)
        self.acc_lp = np.zeros(3)
        self.gyr_lp = np.zeros(3)
        self.rest = 0.0

    def kp(self, n):
        """Kp = kp_scale·exp(−2·|1 − |a|/g|)  (paper eq. 7)."""
        return self.c.kp_scale * math.exp(-2 * abs(1 - n / G)) if self.c.adaptive_kp else self.c.kp_scale

    def _init(self, t, acc):
        n = np.linalg.norm(acc)
        self.t = t
        if not (self.c.acc_min <= n <= self.c.acc_max):
            return "used_gyro_only"
        self.acc_sum = self.acc_sum + acc
        self.init_count += 1
        if self.init_count < self.c.init_samples:
            return "initialized"
        # R_es maps the measured up (acc/|acc|) onto z_e.
        self.q = q_from_two_vectors(self.acc_sum, np.array([0, 0, 1.0]))
        self.acc_lp = self.acc_sum / self.init_count
        self.gyr_lp = self.bias.copy()
        self.omega = np.zeros(3)
        self.e_int = np.zeros(3)
        self.initialized = True
        return "initialized"

    def _rest(self, dt, gyr, acc):
        a_acc = min(1.0, dt / self.c.rest_time)
        a_gyr = min(1.0, 5 * dt / self.c.rest_time)
        self.acc_lp = self.acc_lp + a_acc * (acc - self.acc_lp)
        self.gyr_lp = self.gyr_lp + a_gyr * (gyr - self.gyr_lp)
        quiet = (np.linalg.norm(self.gyr_lp - self.bias) < self.c.rest_gyro and
                 np.linalg.norm(acc - self.acc_lp) < self.c.rest_acc)
        self.rest = self.rest + dt if quiet else 0.0
        if self.rest >= self.c.rest_time:
            self.bias = self.bias + min(1.0, dt / self.c.bias_tau) * (gyr - self.bias)

    def update(self, t, gyr, acc):
        started = self.initialized or self.init_count > 0
        if not (np.isfinite(t) and np.all(np.isfinite(gyr))):
            return "skipped_non_finite"
        if started and t <= self.t:
            return "skipped_time_not_increasing"
        if not self.initialized:
            if not np.all(np.isfinite(acc)):
                return "skipped_non_finite"
            s = self._init(t, acc)
            return "skipped_not_initialized" if s == "used_gyro_only" else s
        if t - self.t > self.c.max_gap:
            reinit = self.reinit_count + 1
            self.__init__(self.c)
            self.reinit_count = reinit
            self._init(t, acc if np.all(np.isfinite(acc)) else np.zeros(3))
            return "gap_reinitialized"
        dt = t - self.t
        n = np.linalg.norm(acc)
        if self.c.use_accelerometer and self.c.rest_bias_estimation and np.all(np.isfinite(acc)):
            self._rest(dt, gyr, acc)
        omega = gyr - self.bias
        self.q_gyro = qmul(self.q_gyro, qexp(omega * dt))
        self.q_gyro /= np.linalg.norm(self.q_gyro)
        self.omega_gyro = omega
        status = "used_gyro_only"
        if self.c.use_accelerometer and np.isfinite(n) and self.c.acc_min <= n <= self.c.acc_max:
            up = qrot(qconj(self.q), np.array([0, 0, 1.0]))   # v̂ = R_esᵀ·z_e
            e = np.cross(acc / n, up)                          # e = a × v̂
            self.e_int = self.e_int + e * dt
            corr = self.kp(n) * e + self.c.ki * self.e_int     # ω + Kp·e + Ki·∫e
            omega = omega + corr
            status = "used"
        elif not self.c.use_accelerometer:
            status = "used"
        self.q = qmul(self.q, qexp(omega * dt))
        self.q /= np.linalg.norm(self.q)
        self.omega = omega
        self.t = t
        return status

    def attitude_at(self, t):
        q = qmul(self.q, qexp(self.omega * (t - self.t)))
        return q / np.linalg.norm(q)

    def rotation_at(self, t):
        """The measured rotation (gyro − bias, no accelerometer corrections) at t: what ΔR comes from."""
        q = qmul(self.q_gyro, qexp(self.omega_gyro * (t - self.t)))
        return q / np.linalg.norm(q)


# ---- 12-state EKF (paper §4) -------------------------------------------------
class MagEkf:
    def __init__(self, config):
        self.c = config
        self.x = np.zeros(STATE_DIM)
        self.P = np.zeros((STATE_DIM, STATE_DIM))
        self.initialized = False
        self.reopen = False
        self.in_window = False
        self.last_nis = 0.0
        self.rate = np.zeros(3)   # rad/s, rotation rate averaged over RATE_TIME_CONSTANT

    def weight(self):
        """A reading's weight: min(1, |rate| / full_weight_rate), at least 1e-3 (residuals.h)."""
        f = self.c.full_weight_rate
        return 1.0 if f <= 0 else float(np.clip(np.linalg.norm(self.rate) / f, 1e-3, 1.0))

    def _prior(self):
        c = self.c
        return (np.array(c.w0, dtype=float), np.array(c.V0, dtype=float),
                np.diag([c.sigma_w0_diag ** 2] * 3 + [c.sigma_w0_offdiag ** 2] * 3 + [c.sigma_V0 ** 2] * 3))

    def _initialize(self, Bp, keep):
        if not keep:
            w0, V0, PwV = self._prior()
            self.x = np.zeros(STATE_DIM)
            self.P = np.zeros((STATE_DIM, STATE_DIM))
            self.x[IW:IW + 6] = w0
            self.x[IV:] = V0
            self.P[IW:, IW:] = PwV
        w = self.x[IW:IW + 6]
        Winv = np.linalg.inv(soft_iron_matrix(w))
        Bc = Winv @ (Bp - self.x[IV:])                  # Bc = W⁻¹(Bp − V)
        J = np.hstack([-Winv @ J_Bp_w(Bc), -Winv])      # ∂Bc/∂[w, V]
        PwV = self.P[IW:, IW:].copy()
        self.x[:3] = Bc
        self.P[:3, IW:] = J @ PwV
        self.P[IW:, :3] = self.P[:3, IW:].T
        self.P[:3, :3] = J @ PwV @ J.T + self.c.sigma_m ** 2 * Winv @ Winv.T
        self.P = 0.5 * (self.P + self.P.T)
        self.initialized = True
        self.reopen = False

    def _rot_var(self, dR, dt):
        rs = self.c.rotation_scale_noise * np.linalg.norm(_so3_log(dR))
        return (self.c.gyro_noise ** 2 + self.c.attitude_noise ** 2) * dt + rs * rs

    def predict(self, dR, dt, extra=0.0):
        if not self.initialized or self.reopen:
            return True
        if not (np.all(np.isfinite(dR)) and np.isfinite(dt) and dt >= 0 and np.isfinite(extra) and extra >= 0):
            return False
        if self.c.full_weight_rate > 0 and dt > 0:
            a = min(1.0, dt / RATE_TIME_CONSTANT)
            self.rate = self.rate + a * (_so3_log(dR) / dt - self.rate)
        if self.in_window:   # the latest solve is propagated as below: the next NIS is against it
            self.C = dR @ self.C
            self.var_pending += self._rot_var(dR, dt) + extra
            self.duration += dt
        # Bc_k = ΔR·Bc_{k−1} (paper eq. 12); F = blkdiag(ΔR, I9).
        F = np.eye(STATE_DIM)
        F[:3, :3] = dR
        self.x[:3] = dR @ self.x[:3]
        self.P = F @ self.P @ F.T
        Bc = self.x[:3]
        # Q_Bc = σθ²·(|Bc|²I − Bc·Bcᵀ) from the rotation uncertainty.
        self.P[:3, :3] += (self._rot_var(dR, dt) + extra) * (Bc @ Bc * np.eye(3) - np.outer(Bc, Bc))
        if self.c.w_random_walk is not None:
            self.P[IW:IW + 6, IW:IW + 6] += np.eye(6) * self.c.w_random_walk ** 2 * dt
        if self.c.V_random_walk is not None:
            self.P[IV:, IV:] += np.eye(3) * self.c.V_random_walk ** 2 * dt
        self.P = 0.5 * (self.P + self.P.T)
        return True

    # Start-up window: MAP of [Bc_0, w, V] over all window readings, by
    # Gauss-Newton with step halving from two starts (see ekf.h); here with
    # explicit sums over the readings.
    def _window_cost(self, theta, jac=True):
        w0, V0, PwV = self._prior()
        info = np.zeros(STATE_DIM)
        info[IW:] = 1.0 / np.diag(PwV)
        mean = np.zeros(STATE_DIM)
        mean[IW:IW + 6] = w0
        mean[IV:] = V0
        dp = mean - theta
        cost = float(dp @ (info * dp))
        Bc0, w, V = theta[:3], theta[IW:IW + 6], theta[IV:]
        W = soft_iron_matrix(w)
        ir = 1.0 / self.c.sigma_m ** 2
        Bp = np.asarray(self.win_Bp)            # (n, 3)
        C = np.asarray(self.win_C)              # (n, 3, 3): Bc_k = C_k·Bc_0
        u = C @ Bc0                             # (n, 3)
        r = Bp - (u @ W.T + V)                  # r_k = Bp_k − (W·C_k·Bc_0 + V)
        a = np.asarray(self.win_a)              # (n,) epoch weights (decayed)
        cost += ir * float(np.sum(a[:, None] * r * r))
        if not jac:
            return cost, None, None
        n = len(Bp)
        J = np.zeros((n, 3, STATE_DIM))
        J[:, :, :3] = W @ C                     # ∂r/∂Bc_0 (sign folded into b)
        x, y, z = u[:, 0], u[:, 1], u[:, 2]
        J[:, 0, 3], J[:, 0, 6], J[:, 0, 7] = x, y, z
        J[:, 1, 4], J[:, 1, 6], J[:, 1, 8] = y, x, z
        J[:, 2, 5], J[:, 2, 7], J[:, 2, 8] = z, x, y
        J[:, :, 9:] = np.eye(3)
        L = np.diag(info) + ir * np.einsum("n,nki,nkj->ij", a, J, J)
        b = info * dp + ir * np.einsum("n,nki,nk->i", a, J, r)
        return cost, L, b

    def _gauss_newton(self, theta):
        cost, L, b = self._window_cost(theta)
        for _ in range(30):
            try:
                delta = np.linalg.solve(L, b)
            except np.linalg.LinAlgError:
                break
            new_cost = self._window_cost(theta + delta, False)[0]
            full_step = True
            for _ in range(20):
                if new_cost <= cost:
                    break
                delta = 0.5 * delta
                full_step = False
                new_cost = self._window_cost(theta + delta, False)[0]
            if not new_cost <= cost:
                break
            theta = theta + delta
            # A full step's predicted decrease δᵀb = δᵀΛδ below 1e-6: within 1e-3 σ of the minimum.
            converged = full_step and delta @ b < 1e-6
            cost, L, b = self._window_cost(theta)
            if converged:
                break
        return theta, L, cost

    def _solve_window(self):
        lin = self.theta.copy()
        lin[IW:IW + 6] = np.array(self.c.w0, dtype=float)
        _, L, b = self._window_cost(lin)
        idx = [0, 1, 2, 9, 10, 11]       # W held at its prior: linear in (Bc_0, V)
        lin[idx] += np.linalg.solve(L[np.ix_(idx, idx)], b[idx])
        ta, La, ca = self._gauss_newton(self.theta.copy())
        tb, Lb, cb = self._gauss_newton(lin)
        theta, L = (tb, Lb) if cb < ca else (ta, La)
        cov0 = np.linalg.inv(L)
        self.theta = theta
        T = np.eye(STATE_DIM)
        T[:3, :3] = self.C
        self.x = theta.copy()
        Bc = self.C @ theta[:3]
        self.x[:3] = Bc
        self.P = T @ cov0 @ T.T
        a, v = np.asarray(self.win_a), np.asarray(self.win_var)
        var_theta = float(a @ v / a.sum()) + self.var_pending   # rotation variance to the weighted epochs
        self.P[:3, :3] += var_theta * (Bc @ Bc * np.eye(3) - np.outer(Bc, Bc))
        self.P = 0.5 * (self.P + self.P.T)
        if np.max(np.diag(self.P)[IV:]) < self.c.init_sigma_V ** 2:
            self.in_window = False

    def update(self, Bp):
        Bp = np.asarray(Bp, dtype=float)
        if not np.all(np.isfinite(Bp)):
            return "skipped_non_finite"
        if not self.initialized or self.reopen:
            first = not self.initialized
            self._initialize(Bp, self.initialized)
            if first and self.c.init_window is not None:
                self.in_window = True
                self.theta = self.x.copy()
                self.C = np.eye(3)
                self.var_pending = 0.0
                self.duration = 0.0
                self.win_Bp, self.win_C, self.win_a, self.win_var = [Bp], [np.eye(3)], [self.weight()], [0.0]
            return "initialized"
        if self.in_window:
            # The NIS against the latest solve, for the change detector; not gated.
            H = H_matrix(self.x[:3], self.x[IW:IW + 6])
            y = Bp - (soft_iron_matrix(self.x[IW:IW + 6]) @ self.x[:3] + self.x[IV:])
            self.last_nis = float(y @ np.linalg.solve(H @ self.P @ H.T + self.c.sigma_m ** 2 * np.eye(3), y))
            # Each epoch's weight decays by exp(−σθ² since it / (σm/F)²) (see ekf.h).
            var_ref = (self.c.sigma_m / 50.0) ** 2
            decay = np.exp(-self.var_pending / var_ref)
            self.win_a = [a * decay for a in self.win_a] + [self.weight()]
            self.win_var = [v + self.var_pending for v in self.win_var] + [0.0]
            self.var_pending = 0.0
            self.win_Bp.append(Bp)
            self.win_C.append(self.C.copy())
            last = self.duration >= self.c.init_window
            if len(self.win_Bp) % self.c.init_solve_every == 0 or last:
                self._solve_window()
            if last:
                self.in_window = False
            return "used"
        Bc, w = self.x[:3], self.x[IW:IW + 6]
        H = H_matrix(Bc, w)
        y = Bp - (soft_iron_matrix(w) @ Bc + self.x[IV:])    # innovation (paper eq. 15)
        R = self.c.sigma_m ** 2 / self.weight() * np.eye(3)   # σm²·I, over the reading's weight
        S = H @ self.P @ H.T + R
        # The NIS against the reading's own noise σm², whatever its weight.
        S0 = H @ self.P @ H.T + self.c.sigma_m ** 2 * np.eye(3)
        self.last_nis = float(y @ np.linalg.solve(S0, y))
        if self.c.chi2_gate is not None and self.last_nis > self.c.chi2_gate:
            return "gated_disturbance"
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x = self.x + K @ y
        IKH = np.eye(STATE_DIM) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ R @ K.T           # Joseph form
        self.P = 0.5 * (self.P + self.P.T)
        return "used"


def _so3_log(R):
    """Rotation vector of R via its quaternion (stable near 0 and π)."""
    tr = np.trace(R)
    # Shepperd's method for the quaternion of R.
    if tr > 0:
        s = 2 * math.sqrt(tr + 1)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * math.sqrt(1 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    return qlog(q)


class Calibrator:
    """Filter on the IMU stream, EKF on the magnetometer stream, joined by
    ΔR = R_es(t1)ᵀ·R_es(t0) between magnetometer epochs."""

    def __init__(self, config):
        self.c = config
        self.filter = MahonyFilter(config.filter)
        self.ekf = MagEkf(config.ekf)
        self.have_prev = False
        self.t_last = None
        self.Bp_last = None
        self.reinit_seen = 0

    def update_imu(self, t, gyr, acc):
        return self.filter.update(t, np.asarray(gyr, float), np.asarray(acc, float))

    def update_mag(self, t, Bp):
        Bp = np.asarray(Bp, dtype=float)
        if not (np.isfinite(t) and np.all(np.isfinite(Bp))):
            return "skipped_non_finite"
        if self.t_last is not None and t <= self.t_last:
            return "skipped_time_not_increasing"
        self.t_last = t
        repeated = self.Bp_last is not None and np.array_equal(Bp, self.Bp_last)
        self.Bp_last = Bp
        if self.c.skip_repeated_mag and repeated:
            return "skipped_repeated"
        if not self.filter.initialized:
            return "skipped_not_initialized"
        tm = t - self.c.mag_time_offset
        q = self.filter.rotation_at(tm)
        if self.have_prev:
            if self.filter.reinit_count != self.reinit_seen or tm - self.t_prev > self.c.max_mag_gap:
                self.ekf.reopen = True
            else:
                dR = qmat(q).T @ qmat(self.q_prev)      # ΔR = R(t1)ᵀ·R(t0), R: measured rotation
                self.ekf.predict(dR, tm - self.t_prev)
        s = self.ekf.update(Bp)
        self.have_prev = True
        self.q_prev = q
        self.t_prev = tm
        self.reinit_seen = self.filter.reinit_count
        return s


def run_calibrator(t, gyr, acc, mag, config):
    """Per-row history like ``ironcal.run_calibrator``: x, P (NaN before the EKF starts), q_es, statuses."""
    n = len(t)
    cal = Calibrator(config)
    X = np.full((n, STATE_DIM), np.nan)
    P = np.full((n, STATE_DIM, STATE_DIM), np.nan)
    Q = np.zeros((n, 4))
    ms, ims = [], []
    for i in range(n):
        ims.append("absent" if np.isnan(gyr[i]).all() else cal.update_imu(t[i], gyr[i], acc[i]))
        ms.append("absent" if np.isnan(mag[i]).all() else cal.update_mag(t[i], mag[i]))
        if cal.ekf.initialized:
            X[i] = cal.ekf.x
            P[i] = cal.ekf.P
        Q[i] = cal.filter.q
    return {"x": X, "P": P, "q_es": Q, "mag_status": ms, "imu_status": ims}
