"""python-control's margins of a gains file's loops, each built without jaxemu's loop plants
where it can: the height and roll loops from the planar `loop_transfer_function` (itself
checked against python-control in tests/test_stability.py), the pitch and yaw loops of a 3-D
file from the continuous plants k14/(s (s + k15)), k16/(s (s + k17)) sampled by python-control
with the discrete PID of Eq. 11/12 written out; and whether the issue figures' bounds
GM >= 6 dB, PM >= 45 deg, Ms <= 2, DM >= 0.03 s hold on every loop.

    python -m benchmarks.margins_check GAINS.json
"""
from __future__ import annotations

import math
import sys

import numpy as np


def loops(g, p, dt: float = 0.01) -> dict:
    import control
    from jaxemu.analysis import stability as S
    out = {n: control.tf(*S.loop_transfer_function(g, n, p), dt) for n in ("height", "roll")}
    if len(g) == 15:
        z = control.tf([1.0, 0.0], [1.0], dt)
        for name, (b, a), (k, kd, ki) in (
                ("pitch", (p.k14, p.k15), (g.k_pitch, g.kd_pitch, g.ki_pitch)),
                ("yaw", (p.k16, p.k17), (g.k_yaw, g.kd_yaw, g.ki_yaw))):
            P = control.sample_system(control.tf([b], [1.0, a, 0.0]), dt, method="zoh")
            C = k + kd * (1 - 1 / z) / dt + ki * dt / (1 - 1 / z)
            out[name] = control.minreal(C * P, verbose=False)
    return out


def main(argv=None) -> int:
    import control
    import jaxemu as je
    from jaxemu.io.gainsfile import read_gains_file
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m benchmarks.margins_check GAINS.json", file=sys.stderr)
        return 2
    try:
        g = read_gains_file(argv[0])["gains"]
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ok = True
    for name, L in loops(g, je.paper_params()).items():
        gm, pm, sm, wpc, wgc, _ = control.stability_margins(L, method="frd")
        stable = bool(np.all(np.abs(control.poles(control.feedback(L, 1))) < 1))
        gm_db, dm, ms = 20 * math.log10(gm), math.radians(pm) / wgc, 1 / sm
        met = stable and gm_db >= 6 and pm >= 45 and ms <= 2 and dm >= 0.03
        ok &= met
        print(f"{name:>6}: stable {stable}  GM {gm_db:.2f} dB  PM {pm:.2f} deg  Ms {ms:.3f}  "
              f"DM {dm:.4f} s  met {met}")
    print("every loop meets GM >= 6 dB, PM >= 45 deg, Ms <= 2, DM >= 0.03 s:", ok)
    return 0


if __name__ == "__main__":
    sys.exit(main())
