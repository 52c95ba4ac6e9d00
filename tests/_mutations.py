"""Mutation demonstrations: each row breaks the library in one place and runs the check that
must catch it; the check must fail (pytest exit code 1). The file is restored after each run
(also when the run fails or is interrupted by Ctrl-C; a SIGKILL would leave it mutated:
`git status` shows it).

    python tests/_mutations.py          # from the repository root, about a minute

Prints one line per row, FAILS (good) or what happened, and exits 1 if any check passed on
its broken library. The rows are the checks added for the "honest suite" (docs/testing.md).
"""
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: (file, text, broken text, test module, -k expression)
ROWS = [
    ("jaxemu/analysis/stability.py", '"gain_margin_db": gm_db,', '"gain_margin_db": gm_db + 0.5,',
     "tests/test_stability.py", "gain_and_delay_margins_are_where"),
    ("jaxemu/scenarios/spread.py", "np.linalg.cholesky(cov + ",
     "np.linalg.cholesky(np.diag(np.diag(cov)) + ",
     "tests/test_identification.py", "draws_of_the_identified_spread"),
    ("jaxemu/control/guidance.py", "A_h = 6.0 * zem_h", "A_h = 6.1 * zem_h",
     "tests/test_divert.py", "zem_zev_without_a_divert"),
    ("jaxemu/analysis/identification.py",
     "             misfit_factor: float = 2.0) -> Identification:",
     "             misfit_factor: float = 20.0) -> Identification:",
     "tests/test_identification.py", "steady_wind"),
    ("jaxemu/cli/margins.py", "v if v is None or isinstance(v, bool) else json_number(v))",
     "v if v is None or isinstance(v, bool) else float(v))",
     "tests/test_stability.py", "infinite_gain_margin"),
    ("jaxemu/emulation/inversion.py", "        t_y = df.y - model.y_v * f.y\n        phi_pos",
     "        t_y = df.y - 1.01 * model.y_v * f.y\n        phi_pos",
     "tests/test_divert.py", "position_inversion_equals_derivatives"),
    ("jaxemu/scenarios/divert.py", "LAND_MISS = 0.5", "LAND_MISS = 0.0005",
     "tests/test_divert.py", "guidance_lands_and_position"),
    ("jaxemu/analysis/composed.py", 'ESTIMATOR_FREE = ("i1", "i2", "obs_h", "obs_phi")',
     'ESTIMATOR_FREE = ("i1", "i2", "obs_h", "obs_phi", "R")',
     "tests/test_adaptation.py", "estimator_free_matches_finite"),
]


def run_row(path, old, new, test, k) -> bool:
    """True when the check fails on the broken library."""
    full = os.path.join(ROOT, path)
    with open(full) as f:
        src = f.read()
    if src.count(old) != 1:
        print(f"STALE          {path}: the text to break is not there once", flush=True)
        return False
    try:
        with open(full, "w") as f:
            f.write(src.replace(old, new))
        t = time.time()
        r = subprocess.run([sys.executable, "-m", "pytest", test, "-q", "-n", "0", "-k", k,
                            "-p", "no:cacheprovider"], capture_output=True, text=True, cwd=ROOT)
        out = r.stdout.strip().splitlines()
        print(f"{'FAILS (good)' if r.returncode == 1 else f'rc={r.returncode}':14s} {path}: "
              f"{new.strip()[:60]!r} -> {test} -k {k}: {out[-1] if out else ''} "
              f"({time.time() - t:.0f} s)", flush=True)
        return r.returncode == 1
    finally:
        with open(full, "w") as f:
            f.write(src)


if __name__ == "__main__":
    sys.exit(0 if all([run_row(*row) for row in ROWS]) else 1)
