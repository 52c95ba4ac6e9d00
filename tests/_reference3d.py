"""Independent plain-NumPy reference of docs SPEC section 14 (three-dimensional emulation).

Written from /work/shared/SPEC.md (sections 1-8 and 14) only; nothing under `jaxemu/` is read or
imported, so this file can be held against the JAX implementation.  Float64 throughout, scalar
`math` in the right-hand sides, a plain Python loop for the closed loop.

Interpretation choices (where SPEC leaves room, the most literal reading; compare against these):

 1. Constants.  `P` is a plain dict keyed by the SPEC names of sections 8 and 14 (`spec_params_3d`
    builds the `paper` / `mars` presets by hand from the tables).  DERIVED, never read from `P`
    (see `derived`): theta_hover = (m_h g_h / k_nl + c_atm^2/2) * 3 / c_atm^3,
    z_theta = k_nl c_atm^3 / (3 m_h), sigma_coll = theta_hover / (m_s g_s), sigma_roll = arm / ixx_s,
    sigma_pitch = arm / iyy_s, sigma_yaw = 1 / izz_s.  k_nl is stored (3*15*117/60.6**3).
 2. model vs params (section 5).  `model=None` means model = P.  The model supplies every inversion
    constant (theta_hover, z_theta, z_w, act_*, k12..k17, k_qz, g_h, m_h, k_nl, c_atm) and the sigmas
    (its m_s, g_s, arm, ixx_s, iyy_s, izz_s); the plants, the spacecraft controller, Eq. 15's
    d2z_s/dt2 and the helicopter's initial theta0 (P's theta_hover) use P.  The torque term
    `k_qz (Gamma - m_h g_h)` inside the helicopter plant uses P.
 3. Trajectory.  z_d(t) = z0 + a2 t^2 + a3 t^3 (a2 = 3(zf - z0)/tf^2, a3 = -2(zf - z0)/tf^3),
    h_d = -z_d and its derivatives up to the 4th (d4h = 0) in closed form; phi_d = phi0 + (phif -
    phi0) t/tf, theta_d = pitch0 + (pitchf - pitch0) t/tf (2nd derivatives 0); psi_d = 0.  Evaluated
    at t_k = k dt, unclamped.
 4. Spacecraft controller (Eq. 6 extended) on P: h = -z, vh = -vz; body rates p, q, r are compared
    directly with the Euler-rate references p_ref, q_ref (SPEC's hover-linearisation decision);
    r_ref = -k_psi psi (no feed-forward, desired yaw 0).  Z = m_s (k_w (w_ref - vh) + g_s) /
    (cos phi cos theta) is not clipped itself; F1..F4 are clipped to [f_min, f_max], N to
    [-n_max, n_max]; the plant, the emulator integrals and the outputs use only the clipped values.
 5. Reference sticks (reference="desired").  "linear": theta_ref = theta_hover + (d2h_d -
    z_w dh_d)/z_theta, its 1st/2nd derivatives (d3h - z_w d2h)/z_theta, (d4h - z_w d3h)/z_theta;
    Gamma_ref (for the yaw feed-forward) = m_h (g_h + d2h_d - z_w dh_d).  "coupled": Gamma_ref =
    m_h (g_h + d2h_d - z_w dh_d) / (cos phi_d cos theta_d), theta_ref = 3 Gamma_ref/(k_nl c_atm^3) +
    1.5/c_atm, with exact 1st and 2nd time derivatives by the quotient rule along the linear angle
    paths (no finite differences); the same Gamma_ref feeds delta_yawref.  Then
    delta_collref = (d2theta_ref + act_a1 dtheta_ref + act_a0 theta_ref)/act_b0,
    delta_rollref = (d2phi_d + k13 dphi_d)/k12, delta_pitchref = (d2theta_d + k15 dtheta_d)/k14,
    delta_yawref = -k_qz (Gamma_ref - m_h g_h)/k16.
 6. newrefs: coll += D d2z_s with d2z_s = -(Z/m_s) cos phi_s cos theta_s + g_s (section 14's form,
    not section 5's planar cos^2 one), Z = F1+F2+F3+F4 of this step's clipped thrusts, phi_s,
    theta_s the spacecraft state at t_k, m_s, g_s from P; roll += D1 phi_s; pitch += D2 theta_s;
    yaw newref = yawref (no D term).
 7. Emulator: delta_coll_emu = sigma_coll (F1+F2+F3+F4); roll/pitch/yaw emu = sigma * I2 of
    (F1 - F2), (F3 - F4), N (clipped N).  I2_k holds inputs of steps 0..k-1 only; after the sticks
    are formed, I2 += I1 dt + u dt^2/2, then I1 += u dt (exact for the held input).  All I start 0.
 8. Stick laws per channel c in (coll, roll, pitch, yaw), gains (k_c, kd_c, ki_c):
    PID(e) = k e_k + kd (e_k - e_{k-1})/dt + ki I_k, I_k = I_{k-1} + e_k dt (the current error is
    in I_k), e_{-1} = e_0, I_{-1} = 0, no anti-windup.
      paper:    e = newref - emu,  stick = emu + PID(e)
      literal:  same with every sigma = 1 (so emu_coll = F1+..+F4 in newtons), stick = PID(e)
      feedback: e_coll = h_s - h_h (= z_h - z_s), e_roll = phi_s - phi_h, e_pitch = theta_s -
                theta_h, e_yaw = psi_s - psi_h; stick = newref + PID(e)
    With saturate=True sticks are clipped to [coll_min, coll_max], [roll_min, roll_max],
    [pitch_min, pitch_max], [yaw_min, yaw_max]; the clipped values drive the helicopter and are the
    outputs delta_*.  The PID's dt is the simulation dt.
 9. Step order (section 6): at t_k read both states, desired trajectory, thrusts (clip), emulator
    signals, reference sticks, newrefs, PIDs, sticks (clip); then RK4 both plants over [t_k, t_k+dt]
    with inputs held (the right-hand sides are autonomous), then the double integrals.
10. Initial states: spacecraft (0, 0, z0, 0, 0, 0, phi0, pitch0, 0, 0, 0, 0); helicopter the same
    plus theta0 = theta_hover(P), dtheta0 = 0.  Angles not wrapped.
11. Rotor thrust Gamma = k_nl (c_atm^3/3 theta0 - c_atm^2/2) is not clipped at zero; the Euler
    kinematics are not guarded at theta = +-pi/2.
12. Outputs: z with the paper's NED sign (the state's z itself); delta_*ref are the reference sticks
    before the D terms; extra outputs emu_* (emulator signals) and delta_*_newref.
"""
import math

import numpy as np

__all__ = ["spec_params_3d", "derived", "spacecraft3d_rhs", "helicopter3d_rhs", "rk4",
           "rotor_thrust", "desired3d", "reference_sticks3d", "controller3d", "initial_states_3d",
           "simulate_reference_3d", "replay_3d",
           "GAINS3D_FIELDS"]

GAINS3D_FIELDS = ("k_coll", "kd_coll", "ki_coll", "k_roll", "kd_roll", "ki_roll",
                  "k_pitch", "kd_pitch", "ki_pitch", "k_yaw", "kd_yaw", "ki_yaw", "d", "d1", "d2")


def spec_params_3d(preset="paper", **overrides):
    """SPEC sections 8 and 14 constants, typed in by hand, as a plain dict."""
    P = dict(
        # spacecraft (section 8)
        g_s=9.81, m_s=350.0, ixx_s=250.0, arm=1.2, k_z=1.0, k_w=4.0, k_phi=2.0, k_p=8.0,
        feedforward=1.0, f_min=-math.inf, f_max=math.inf,
        # helicopter (section 8)
        g_h=9.81, m_h=15.0, k_nl=3 * 15 * 117 / 60.6 ** 3, c_atm=60.6,
        act_a1=21.0, act_a0=225.0, act_b0=225.0, z_w=-0.68, y_v=-0.15, k12=86.0, k13=8.0,
        coll_min=-0.218, coll_max=0.314, roll_min=-0.14, roll_max=0.14,
        # section 14
        iyy_s=300.0, izz_s=400.0, k_theta=2.0, k_q=8.0, k_psi=1.0, k_r=4.0, n_max=math.inf,
        k14=64.0, k15=6.0, k16=40.0, k17=4.0, k_qz=0.02, x_u=-0.12,
        pitch_min=-0.14, pitch_max=0.14, yaw_min=-0.2, yaw_max=0.2,
    )
    if preset == "mars":
        P.update(g_s=3.711, f_min=0.0, f_max=3000.0, n_max=200.0)
    elif preset != "paper":
        raise ValueError(f"unknown preset {preset!r}")
    for k in overrides:
        if k not in P:
            raise ValueError(f"unknown constant {k!r}")
    P.update(overrides)
    return P


def derived(P):
    """Constants SPEC defines from others (sections 3, 5, 14); never taken from P."""
    theta_hover = (P["m_h"] * P["g_h"] / P["k_nl"] + P["c_atm"] ** 2 / 2) * 3 / P["c_atm"] ** 3
    return dict(
        theta_hover=theta_hover,
        z_theta=P["k_nl"] * P["c_atm"] ** 3 / (3 * P["m_h"]),
        sigma_coll=theta_hover / (P["m_s"] * P["g_s"]),
        sigma_roll=P["arm"] / P["ixx_s"],
        sigma_pitch=P["arm"] / P["iyy_s"],
        sigma_yaw=1.0 / P["izz_s"],
    )


def _b3(phi, th, psi):
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(psi), math.cos(psi)
    return (cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf)


def _euler_rates(phi, th, p, q, r):
    sf, cf = math.sin(phi), math.cos(phi)
    a = q * sf + r * cf
    return p + a * math.tan(th), q * cf - r * sf, a / math.cos(th)


def rotor_thrust(theta0, P):
    c = P["c_atm"]
    return P["k_nl"] * (c ** 3 / 3 * theta0 - c ** 2 / 2)


def spacecraft3d_rhs(x, u, P):
    """d/dt of (x, y, z, vx, vy, vz, phi, theta, psi, p, q, r); u = (F1, F2, F3, F4, N)."""
    _, _, _, vx, vy, vz, phi, th, psi, p, q, r = (float(v) for v in x)
    F1, F2, F3, F4, N = (float(v) for v in u)
    Z = F1 + F2 + F3 + F4
    L = P["arm"] * (F1 - F2)
    M = P["arm"] * (F3 - F4)
    b1, b2, b3 = _b3(phi, th, psi)
    a = Z / P["m_s"]
    dphi, dth, dpsi = _euler_rates(phi, th, p, q, r)
    ixx, iyy, izz = P["ixx_s"], P["iyy_s"], P["izz_s"]
    return np.array([
        vx, vy, vz,
        -a * b1, -a * b2, -a * b3 + P["g_s"],
        dphi, dth, dpsi,
        (L + (iyy - izz) * q * r) / ixx,
        (M + (izz - ixx) * r * p) / iyy,
        (N + (ixx - iyy) * p * q) / izz,
    ])


def helicopter3d_rhs(x, sticks, P):
    """d/dt of (x, y, z, vx, vy, vz, phi, theta, psi, p, q, r, theta0, dtheta0);
    sticks = (delta_coll, delta_roll, delta_pitch, delta_yaw)."""
    _, _, _, vx, vy, vz, phi, th, psi, p, q, r, th0, dth0 = (float(v) for v in x)
    dc, dr_, dp_, dy_ = (float(v) for v in sticks)
    G = rotor_thrust(th0, P)
    b1, b2, b3 = _b3(phi, th, psi)
    a = G / P["m_h"]
    dphi, dth, dpsi = _euler_rates(phi, th, p, q, r)
    return np.array([
        vx, vy, vz,
        -a * b1 + P["x_u"] * vx,
        -a * b2 + P["y_v"] * vy,
        -a * b3 + P["g_h"] + P["z_w"] * vz,
        dphi, dth, dpsi,
        -P["k13"] * p + P["k12"] * dr_,
        -P["k15"] * q + P["k14"] * dp_,
        -P["k17"] * r + P["k16"] * dy_ + P["k_qz"] * (G - P["m_h"] * P["g_h"]),
        dth0,
        -P["act_a1"] * dth0 - P["act_a0"] * th0 + P["act_b0"] * dc,
    ])


def rk4(f, x, u, P, dt):
    """One classic RK4 step of the autonomous x' = f(x, u, P) with u held."""
    x = np.asarray(x, dtype=np.float64)
    k1 = f(x, u, P)
    k2 = f(x + 0.5 * dt * k1, u, P)
    k3 = f(x + 0.5 * dt * k2, u, P)
    k4 = f(x + dt * k3, u, P)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _tget(traj, name, default=None):
    if isinstance(traj, dict):
        v = traj.get(name, default)
    else:
        v = getattr(traj, name, default)
    if v is None:
        raise KeyError(name)
    return float(v)


def desired3d(t, traj):
    """Desired trajectory at t: altitude h_d = -z_d with derivatives 0..4, roll and pitch lines
    with derivatives 0..2 (section 4, Eq. 1, 2; section 14)."""
    z0, tf = _tget(traj, "z0"), _tget(traj, "tf")
    zf = _tget(traj, "zf", 0.0)
    phi0, phif = _tget(traj, "phi0"), _tget(traj, "phif", 0.0)
    th0, thf = _tget(traj, "pitch0"), _tget(traj, "pitchf", 0.0)
    a2 = 3.0 * (zf - z0) / tf ** 2
    a3 = -2.0 * (zf - z0) / tf ** 3
    z = z0 + a2 * t ** 2 + a3 * t ** 3
    dz = 2 * a2 * t + 3 * a3 * t ** 2
    d2z = 2 * a2 + 6 * a3 * t
    d3z = 6 * a3
    b1 = (phif - phi0) / tf
    c1 = (thf - th0) / tf
    return dict(h=-z, dh=-dz, d2h=-d2z, d3h=-d3z, d4h=0.0,
                phi=phi0 + b1 * t, dphi=b1, d2phi=0.0,
                theta=th0 + c1 * t, dtheta=c1, d2theta=0.0, psi=0.0)


def reference_sticks3d(t, traj, M, inversion="linear"):
    """(delta_collref, delta_rollref, delta_pitchref, delta_yawref) of section 14 along the desired
    trajectory, with the model constants M; exact derivatives."""
    dd = desired3d(t, traj)
    der = derived(M)
    zw = M["z_w"]
    h1, h2, h3, h4 = dd["dh"], dd["d2h"], dd["d3h"], dd["d4h"]
    A = M["m_h"] * (M["g_h"] + h2 - zw * h1)       # m_h (g_h + d2h - z_w dh)
    if inversion == "linear":
        zt = der["z_theta"]
        th = der["theta_hover"] + (h2 - zw * h1) / zt
        dth = (h3 - zw * h2) / zt
        d2th = (h4 - zw * h3) / zt
        gamma_ref = A
    elif inversion == "coupled":
        A1 = M["m_h"] * (h3 - zw * h2)
        A2 = M["m_h"] * (h4 - zw * h3)
        phi, b = dd["phi"], dd["dphi"]
        tht, c = dd["theta"], dd["dtheta"]
        sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(tht), math.cos(tht)
        B = cf * ct
        B1 = -b * sf * ct - c * cf * st
        B2 = -(b * b + c * c) * B + 2.0 * b * c * sf * st
        C = 1.0 / B
        C1 = -B1 / B ** 2
        C2 = -B2 / B ** 2 + 2.0 * B1 ** 2 / B ** 3
        G, G1, G2 = A * C, A1 * C + A * C1, A2 * C + 2.0 * A1 * C1 + A * C2
        kc = 3.0 / (M["k_nl"] * M["c_atm"] ** 3)
        th = kc * G + 1.5 / M["c_atm"]
        dth = kc * G1
        d2th = kc * G2
        gamma_ref = G
    else:
        raise ValueError(f"unknown inversion {inversion!r}")
    coll = (d2th + M["act_a1"] * dth + M["act_a0"] * th) / M["act_b0"]
    roll = (dd["d2phi"] + M["k13"] * dd["dphi"]) / M["k12"]
    pitch = (dd["d2theta"] + M["k15"] * dd["dtheta"]) / M["k14"]
    yaw = -M["k_qz"] * (gamma_ref - M["m_h"] * M["g_h"]) / M["k16"]
    return coll, roll, pitch, yaw


def controller3d(t, xs, traj, P):
    """Section 14's extended Eq. 6: np.array((F1, F2, F3, F4, N)), thrusts clipped to
    [f_min, f_max], N to [-n_max, n_max]."""
    _, _, z, _, _, vz, phi, th, psi, p, q, r = (float(v) for v in xs)
    dd = desired3d(t, traj)
    ff = P["feedforward"]
    h, vh = -z, -vz
    w_ref = ff * dd["dh"] + P["k_z"] * (dd["h"] - h)
    Z = P["m_s"] * (P["k_w"] * (w_ref - vh) + P["g_s"]) / (math.cos(phi) * math.cos(th))
    p_ref = ff * dd["dphi"] + P["k_phi"] * (dd["phi"] - phi)
    L = P["ixx_s"] * P["k_p"] * (p_ref - p)
    q_ref = ff * dd["dtheta"] + P["k_theta"] * (dd["theta"] - th)
    Mm = P["iyy_s"] * P["k_q"] * (q_ref - q)
    r_ref = -P["k_psi"] * psi
    N = P["izz_s"] * P["k_r"] * (r_ref - r)
    arm = P["arm"]
    F = np.array([Z / 4 + L / (2 * arm), Z / 4 - L / (2 * arm),
                  Z / 4 + Mm / (2 * arm), Z / 4 - Mm / (2 * arm)])
    F = np.clip(F, P["f_min"], P["f_max"])
    N = min(max(N, -P["n_max"]), P["n_max"])
    return np.array([F[0], F[1], F[2], F[3], N])


def initial_states_3d(z0, phi0, pitch0, P):
    xs0 = np.array([0.0, 0.0, z0, 0.0, 0.0, 0.0, phi0, pitch0, 0.0, 0.0, 0.0, 0.0])
    xh0 = np.concatenate([xs0, [derived(P)["theta_hover"], 0.0]])
    return xs0, xh0


def simulate_reference_3d(z0, phi0, pitch0, tf, gains, mode, inversion, P, dt=0.01,
                          saturate=True, *, zf=0.0, phif=0.0, pitchf=0.0, model=None):
    """Section 14's closed loop with reference="desired"; a dict of NumPy arrays (see module doc)."""
    if mode not in ("paper", "literal", "feedback"):
        raise ValueError(f"unknown mode {mode!r}")
    if inversion not in ("linear", "coupled"):
        raise ValueError(f"unknown inversion {inversion!r}")
    g = [float(v) for v in gains]
    if len(g) != 15:
        raise ValueError("gains must have the 15 Gains3D fields")
    kpid = [g[0:3], g[3:6], g[6:9], g[9:12]]
    D, D1, D2 = g[12], g[13], g[14]
    M = P if model is None else model
    der = derived(M)
    if mode == "literal":
        sig = (1.0, 1.0, 1.0, 1.0)
    else:
        sig = (der["sigma_coll"], der["sigma_roll"], der["sigma_pitch"], der["sigma_yaw"])
    lo = (P["coll_min"], P["roll_min"], P["pitch_min"], P["yaw_min"])
    hi = (P["coll_max"], P["roll_max"], P["pitch_max"], P["yaw_max"])
    traj = dict(z0=z0, phi0=phi0, pitch0=pitch0, tf=tf, zf=zf, phif=phif, pitchf=pitchf)

    n = int(round(tf / dt))
    xs = np.zeros((n + 1, 12))
    xh = np.zeros((n + 1, 14))
    xs[0], xh[0] = initial_states_3d(z0, phi0, pitch0, P)
    U = np.zeros((n, 5))
    S = np.zeros((n, 4))
    REF = np.zeros((n, 4))
    NEWREF = np.zeros((n, 4))
    EMU = np.zeros((n, 4))
    I1 = [0.0, 0.0, 0.0]          # roll (F1-F2), pitch (F3-F4), yaw (N)
    I2 = [0.0, 0.0, 0.0]
    e_prev = [None] * 4
    I_pid = [0.0] * 4

    for k in range(n):
        t = k * dt
        s, hx = xs[k], xh[k]
        u = controller3d(t, s, traj, P)
        F1, F2, F3, F4, N = (float(v) for v in u)
        Z = F1 + F2 + F3 + F4
        emu = (sig[0] * Z, sig[1] * I2[0], sig[2] * I2[1], sig[3] * I2[2])
        ref = reference_sticks3d(t, traj, M, inversion)
        phi_s, th_s = float(s[6]), float(s[7])
        d2z_s = -(Z / P["m_s"]) * math.cos(phi_s) * math.cos(th_s) + P["g_s"]
        newref = (ref[0] + D * d2z_s, ref[1] + D1 * phi_s, ref[2] + D2 * th_s, ref[3])
        if mode == "feedback":
            err = (float(hx[2]) - float(s[2]),        # h_s - h_h = z_h - z_s
                   phi_s - float(hx[6]), th_s - float(hx[7]), float(s[8]) - float(hx[8]))
        else:
            err = tuple(newref[c] - emu[c] for c in range(4))
        sticks = []
        for c in range(4):
            e = err[c]
            ep = e if e_prev[c] is None else e_prev[c]
            I_pid[c] += e * dt
            kp, kd, ki = kpid[c]
            pid = kp * e + kd * (e - ep) / dt + ki * I_pid[c]
            e_prev[c] = e
            if mode == "paper":
                st = emu[c] + pid
            elif mode == "literal":
                st = pid
            else:
                st = newref[c] + pid
            if saturate:
                st = min(max(st, lo[c]), hi[c])
            sticks.append(st)
        U[k] = u
        S[k] = sticks
        REF[k] = ref
        NEWREF[k] = newref
        EMU[k] = emu
        xs[k + 1] = rk4(spacecraft3d_rhs, s, u, P, dt)
        xh[k + 1] = rk4(helicopter3d_rhs, hx, S[k], P, dt)
        for j, uj in enumerate((F1 - F2, F3 - F4, N)):
            I2[j] += I1[j] * dt + uj * dt * dt / 2.0
            I1[j] += uj * dt

    out = dict(t=np.arange(n + 1) * dt, xs=xs, xh=xh)
    for i, name in enumerate(("x", "y", "z", None, None, None, "phi", "theta", "psi")):
        if name is not None:
            out[name + "_s"] = xs[:, i].copy()
            out[name + "_h"] = xh[:, i].copy()
    for i, name in enumerate(("f1", "f2", "f3", "f4", "n_yaw")):
        out[name] = U[:, i].copy()
    for i, name in enumerate(("coll", "roll", "pitch", "yaw")):
        out["delta_" + name] = S[:, i].copy()
        out["delta_" + name + "ref"] = REF[:, i].copy()
        out["delta_" + name + "_newref"] = NEWREF[:, i].copy()
        out["emu_" + name] = EMU[:, i].copy()
    return out


def replay_3d(xs0, xh0, thrusts, sticks, P, dt=0.01):
    """Both plants from xs0, xh0 under recorded inputs held per step (thrusts (n, 5), sticks (n, 4)),
    RK4; returns (xs (n+1, 12), xh (n+1, 14))."""
    thrusts = np.asarray(thrusts, dtype=np.float64)
    sticks = np.asarray(sticks, dtype=np.float64)
    n = thrusts.shape[0]
    if sticks.shape[0] != n:
        raise ValueError("thrusts and sticks must have the same number of steps")
    xs = np.zeros((n + 1, 12))
    xh = np.zeros((n + 1, 14))
    xs[0] = np.asarray(xs0, dtype=np.float64)
    xh[0] = np.asarray(xh0, dtype=np.float64)
    for k in range(n):
        xs[k + 1] = rk4(spacecraft3d_rhs, xs[k], thrusts[k], P, dt)
        xh[k + 1] = rk4(helicopter3d_rhs, xh[k], sticks[k], P, dt)
    return xs, xh
