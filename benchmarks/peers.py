"""Peers of jaxemu for the benchmarks: the same SPEC model written as a careful NumPy user
would (batched arrays, one Python loop over time, classic RK4), and the closed loop through
`scipy.integrate.solve_ivp` one trajectory at a time.

Both cover the three stick laws with the linear inversion (the model's defaults), stick saturation
and the desired-trajectory reference; they reduce the run to max/RMS e_z and e_phi on the fly.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["simulate_numpy", "simulate_scipy"]


def _consts(p):
    th_h = (p.m_h * p.g_h / p.k_nl + p.c_atm**2 / 2.0) * 3.0 / p.c_atm**3
    z_th = p.k_nl * p.c_atm**3 / (3.0 * p.m_h)
    return th_h, z_th


def _desired(z0, phi0, tf, t):
    dz = 0.0 - z0
    a2, a3 = 3.0 * dz / tf**2, -2.0 * dz / tf**3
    b1 = (0.0 - phi0) / tf
    h = -(z0 + a2 * t**2 + a3 * t**3)
    dh = -(2 * a2 * t + 3 * a3 * t**2)
    d2h = -(2 * a2 + 6 * a3 * t)
    d3h = -(6 * a3) + 0.0 * t
    return h, dh, d2h, d3h, phi0 + b1 * t, b1 + 0.0 * t


def _references(z0, phi0, tf, t, p):
    th_h, z_th = _consts(p)
    h, dh, d2h, d3h, _, dphi = _desired(z0, phi0, tf, t)
    th = th_h + (d2h - p.z_w * dh) / z_th
    dth = (d3h - p.z_w * d2h) / z_th
    d2th = (0.0 - p.z_w * d3h) / z_th
    coll = (d2th + p.act_a1 * dth + p.act_a0 * th) / p.act_b0
    roll = (0.0 + p.k13 * dphi) / p.k12
    return coll, roll


def _f_spacecraft(x, f1, f2, p):
    h, w, phi, q, y, vy = x
    Z, L = f1 + f2, p.arm * f1 - p.arm * f2
    c = np.cos(phi)
    return np.stack([w * c, -p.g_s * c + Z / p.m_s, q, L / p.ixx_s, vy, Z * np.sin(phi) / p.m_s])


def _f_helicopter(x, dc, dr, p):
    h, v, phi, q, th, dth, y, vy = x
    gam = p.k_nl * (p.c_atm**3 / 3.0 * th - p.c_atm**2 / 2.0)
    return np.stack([v, gam * np.cos(phi) / p.m_h - p.g_h + p.z_w * v, q, -p.k13 * q + p.k12 * dr,
                     dth, -p.act_a1 * dth - p.act_a0 * th + p.act_b0 * dc, vy,
                     gam * np.sin(phi) / p.m_h + p.y_v * vy])


def _rk4(f, x, a, b, p, dt):
    k1 = f(x, a, b, p)
    k2 = f(x + dt / 2 * k1, a, b, p)
    k3 = f(x + dt / 2 * k2, a, b, p)
    k4 = f(x + dt * k3, a, b, p)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class _Loop:
    """The controller, the emulator (PID state, double integral) of one batch, step by step."""

    def __init__(self, z0, phi0, tf, gains, p, dt, mode, saturate):
        self.z0, self.phi0, self.tf, self.g, self.p = z0, phi0, tf, gains, p
        self.dt, self.mode, self.saturate = dt, mode, saturate
        th_h, _ = _consts(p)
        self.s_coll, self.s_roll = ((1.0, 1.0) if mode == "literal"
                                    else (th_h / (p.m_s * p.g_s), p.arm / p.ixx_s))
        B = np.shape(z0)[0]
        self.i1, self.i2 = np.zeros(B), np.zeros(B)
        self.pid = {c: [np.zeros(B), np.zeros(B)] for c in ("coll", "roll")}
        self.k = 0

    def thrust(self, t, xs):
        p = self.p
        h_d, dh_d, _, _, phi_d, dphi_d = _desired(self.z0, self.phi0, self.tf, t)
        c = np.cos(xs[2])
        w_ref = p.feedforward * dh_d + p.k_z * (h_d - xs[0])
        Z = p.k_w * p.m_s * (w_ref - xs[1]) + p.m_s * p.g_s * c
        p_ref = p.feedforward * dphi_d + p.k_phi * (phi_d - xs[2])
        L = p.ixx_s * p.k_p * (p_ref - xs[3])
        f1, f2 = (L + p.arm * Z) / (2 * p.arm), (p.arm * Z - L) / (2 * p.arm)
        return np.clip(f1, p.f_min, p.f_max), np.clip(f2, p.f_min, p.f_max)

    def _pid(self, name, e, kp, kd, ki):
        integ, prev = self.pid[name]
        de = e - prev if self.k > 0 else 0.0 * e
        integ = integ + e * self.dt
        self.pid[name] = [integ, e]
        return kp * e + kd * de / self.dt + ki * integ

    def sticks(self, cref, rref, f1, f2, xs, xh):
        g, p = self.g, self.p
        c = np.cos(xs[2])
        d2z = -c * (-p.g_s * c + (f1 + f2) / p.m_s)
        emu_c, emu_r = self.s_coll * (f1 + f2), self.s_roll * self.i2
        new_c, new_r = cref + g.d * d2z, rref + g.d1 * xs[2]
        if self.mode == "feedback":
            ec, er = xs[0] - xh[0], xs[2] - xh[2]
        else:
            ec, er = new_c - emu_c, new_r - emu_r
        uc = self._pid("coll", ec, g.k_coll, g.kd_coll, g.ki_coll)
        ur = self._pid("roll", er, g.k_roll, g.kd_roll, g.ki_roll)
        if self.mode == "paper":
            dc, dr = emu_c + uc, emu_r + ur
        elif self.mode == "literal":
            dc, dr = uc, ur
        else:
            dc, dr = new_c + uc, new_r + ur
        if self.saturate:
            dc, dr = np.clip(dc, p.coll_min, p.coll_max), np.clip(dr, p.roll_min, p.roll_max)
        u = f1 - f2
        self.i2 = self.i2 + self.i1 * self.dt + u * self.dt**2 / 2
        self.i1 = self.i1 + u * self.dt
        self.k += 1
        return dc, dr


def _init(z0, phi0, p):
    B = len(z0)
    th_h, _ = _consts(p)
    xs = np.stack([-z0, np.zeros(B), phi0, np.zeros(B), np.zeros(B), np.zeros(B)])
    xh = np.stack([-z0, np.zeros(B), phi0, np.zeros(B), np.full(B, th_h), np.zeros(B),
                   np.zeros(B), np.zeros(B)])
    return xs, xh


def _errors(ez_max, ez_sum, ephi_max, ephi_sum, n):
    return {"max_ez": ez_max, "rms_ez": np.sqrt(ez_sum / (n + 1)), "max_ephi": ephi_max,
            "rms_ephi": np.sqrt(ephi_sum / (n + 1))}


def simulate_numpy(z0, phi0, tf, gains, params, *, dt=0.01, mode="paper", saturate=True,
                   dtype=np.float64, controller=None, states=False):
    """Batched NumPy RK4 of the closed loop; all trajectories share tf (scalar).

    `controller(t, xs) -> (f1, f2)` (NumPy, may keep state of its own; xs is the (6, B)
    spacecraft state h, w, phi, p, y, v_y) replaces Eq. 6; its thrusts are clipped like Eq. 6's.
    `states=True` also returns the (n + 1, B) altitudes and rolls of both crafts."""
    z0 = np.asarray(z0, dtype)
    phi0 = np.asarray(phi0, dtype) + 0 * z0
    n = int(round(tf / dt))
    t = (np.arange(n) * dt).astype(dtype)
    cref, rref = _references(z0[None, :], phi0[None, :], dtype(tf), t[:, None], params)
    loop = _Loop(z0, phi0, dtype(tf), gains, params, dtype(dt), mode, saturate)
    xs, xh = _init(z0, phi0, params)
    xs, xh = xs.astype(dtype), xh.astype(dtype)
    ez_max = ez_sum = ephi_max = ephi_sum = 0.0
    hist = []
    for k in range(n + 1):
        ez, ephi = xs[0] - xh[0], xh[2] - xs[2]
        ez_max, ez_sum = np.maximum(ez_max, np.abs(ez)), ez_sum + ez**2
        ephi_max, ephi_sum = np.maximum(ephi_max, np.abs(ephi)), ephi_sum + ephi**2
        if states:
            hist.append((xs[0], xs[2], xh[0], xh[2]))
        if k == n:
            break
        if controller is None:
            f1, f2 = loop.thrust(t[k], xs)
        else:
            f1, f2 = (np.clip(f, params.f_min, params.f_max) for f in controller(t[k], xs))
        dc, dr = loop.sticks(cref[k], rref[k], f1, f2, xs, xh)
        xs = _rk4(_f_spacecraft, xs, f1, f2, params, dt)
        xh = _rk4(_f_helicopter, xh, dc, dr, params, dt)
    out = _errors(ez_max, ez_sum, ephi_max, ephi_sum, n)
    if states:
        out.update(zip(("h_s", "phi_s", "h_h", "phi_h"), map(np.array, zip(*hist))))
    return out


def simulate_scipy(z0, phi0, tf, gains, params, *, dt=0.01, mode="paper", saturate=True,
                   rtol=1e-8, atol=1e-10):
    """One trajectory: the emulator as in the NumPy peer, both plants integrated over every
    zero-order-hold interval by `solve_ivp` (RK45)."""
    z0, phi0 = np.atleast_1d(np.asarray(z0, float)), np.atleast_1d(np.asarray(phi0, float))
    n = int(round(tf / dt))
    loop = _Loop(z0, phi0, float(tf), gains, params, dt, mode, saturate)
    xs, xh = _init(z0, phi0, params)
    x = np.concatenate([xs[:, 0], xh[:, 0]])
    ez_max = ez_sum = ephi_max = ephi_sum = 0.0
    for k in range(n + 1):
        xs, xh = x[:6, None], x[6:, None]
        ez, ephi = float(xs[0, 0] - xh[0, 0]), float(xh[2, 0] - xs[2, 0])
        ez_max, ez_sum = max(ez_max, abs(ez)), ez_sum + ez**2
        ephi_max, ephi_sum = max(ephi_max, abs(ephi)), ephi_sum + ephi**2
        if k == n:
            break
        t = k * dt
        cref, rref = _references(z0, phi0, float(tf), np.array([t]), params)
        f1, f2 = loop.thrust(t, xs)
        dc, dr = loop.sticks(cref, rref, f1, f2, xs, xh)
        rhs = lambda _, s: np.concatenate([_f_spacecraft(s[:6, None], f1, f2, params)[:, 0],
                                           _f_helicopter(s[6:, None], dc, dr, params)[:, 0]])
        x = solve_ivp(rhs, (0.0, dt), x, rtol=rtol, atol=atol).y[:, -1]
    return _errors(ez_max, ez_sum, ephi_max, ephi_sum, n)
