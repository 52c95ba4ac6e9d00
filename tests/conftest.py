import gc
import os
import tempfile

#: XLA flags of every test process (set before JAX starts its backend; the CLI subprocesses the
#: tests start inherit them). XLA:CPU's legacy elemental emitters instead of its fusion emitters:
#: the suite is compile-bound, and they compile a program about 1.5x faster (a 3-D
#: `simulate`, a tuning step) while running it up to 2x slower. The results agree: the golden
#: arrays, written by the default compiler, are matched to 1e-12 (test_golden.py). What users
#: run is not changed (docs/testing.md, "Suite time").
TEST_XLA_FLAGS = "--xla_cpu_use_fusion_emitters=false"
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAGS}".strip()
#: And with most of XLA's optimisations off (`jax_disable_most_optimizations`: LLVM at O0, no
#: expensive passes), for every test process and, through the environment, the subprocesses:
#: with the legacy emitters, XLA compiles a program in about half the time (0.44-0.66 s
#: against 1.00-1.35 s for a planar feedback rollout) and runs it 2-3x slower; the results
#: agree to rounding. Unoptimised code does not give two programs of the same arithmetic the
#: same last bits, so the checks that claim that run under the compiler users run
#: (`optimizing_compiler` below). Measured: docs/testing.md, "The compiler the tests use".
os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1"

import jax  # noqa: E402  (after XLA_FLAGS)
import numpy as np
import pytest

import jaxemu as je

# One persistent XLA compilation cache per test run, shared by the xdist workers and the CLI
# subprocesses the tests start (many tests compile the same programs; the run id keeps runs
# apart, so a run never reuses an earlier run's programs). Every program is written, however
# short its compile: the small ones (eager jnp operations, ~0.05 s each, thousands of them)
# are compiled again by the other worker and by every subprocess otherwise (measured: a
# second run of two test files on a warm cache 53 s with the 0.5 s threshold, 37 s without).
_run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or f"pid{os.getpid()}"
_cache = os.path.join(tempfile.gettempdir(), f"jaxemu-test-xla-cache-{_run}")
os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"      # the subprocesses too
jax.config.update("jax_compilation_cache_dir", _cache)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_disable_most_optimizations", True)

# Python's cyclic garbage collector collects less often in the test processes: tracing and
# lowering allocate millions of short-lived objects, and with the default (700, 10, 10) a
# worker ran a full collection every few seconds over its heap of compiled programs. The older
# generations keep their default ratios, so cycles are still collected; only memory and
# timing can differ. What was measured: docs/testing.md, "Timeouts, compile cache and layout".
# The subprocesses the tests start keep the default thresholds (the benchmark smoke script
# sets these too).
GC_THRESHOLDS = (100_000, 10, 10)
gc.set_threshold(*GC_THRESHOLDS)


def run_with_default_compiler(module: str, func: str) -> dict:
    """`func()` of the test module `module` (tests/<module>.py) run in a child interpreter that
    compiles with XLA's default flags and optimisations (this run's TEST_XLA_FLAGS and
    JAX_DISABLE_MOST_OPTIMIZATIONS removed): for the checks that hold bit for bit only under
    the code generator users run (the `optimizing_compiler` marker keeps the test flags).
    `func` returns a JSON-able dict, which comes back; a failing child raises AssertionError
    with its stderr."""
    import json
    import subprocess
    import sys
    flags = os.environ.get("XLA_FLAGS", "").replace(TEST_XLA_FLAGS, "").strip()
    env = {k: v for k, v in os.environ.items() if k != "JAX_DISABLE_MOST_OPTIMIZATIONS"}
    here = os.path.dirname(os.path.abspath(__file__))
    code = (f"import json, sys; sys.path.insert(0, {here!r}); import {module} as m; "
            f"print('RESULT ' + json.dumps(m.{func}()), flush=True); "
            f"import os; os._exit(0)")     # not waiting for its programs to be freed (~0.5 s)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=600, cwd=os.path.dirname(here),
                       env={**env, "XLA_FLAGS": flags})
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and lines, r.stderr[-3000:]
    return json.loads(lines[-1][len("RESULT "):])


def lapack_calls(hlo: str) -> list[str]:
    """The LAPACK custom calls of a lowered program's text (`jax.jit(f).lower(...).as_text()`);
    each line carries its `num_batch_dims` (batched ones were seen to deadlock the CPU pool)."""
    return [ln for ln in hlo.splitlines() if "custom_call @lapack" in ln]


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """A test marked `optimizing_compiler` (its check holds bit for bit only under the compiler
    users run) compiles with XLA's optimisations on, as outside the tests; its fixtures too
    (this runs before they are set up). Each switch between marked and unmarked tests clears
    JAX's in-memory caches (`jax.clear_caches()`): the flag is not part of their keys (it is
    of the persistent cache's), and a program compiled under the other setting was measured
    to be reused. So no test mixes programs of the two settings."""
    marked = item.get_closest_marker("optimizing_compiler") is not None
    if marked == jax.config.read("jax_disable_most_optimizations"):     # a switch
        jax.clear_caches()
        jax.config.update("jax_disable_most_optimizations", not marked)
        if marked:                              # and the subprocesses it starts
            os.environ.pop("JAX_DISABLE_MOST_OPTIMIZATIONS", None)
        else:
            os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1"


def pytest_collection_modifyitems(config, items):
    """In each module, the `optimizing_compiler` tests first (in their order), so that a
    worker switches compilers twice per such module (hook above), not at each test."""
    order = {}
    for item in items:
        order.setdefault(item.nodeid.split("::")[0], len(order))
        if item.get_closest_marker("optimizing_compiler") is not None:
            _check_fixture_scopes(item)
    items.sort(key=lambda it: (order[it.nodeid.split("::")[0]],
                               it.get_closest_marker("optimizing_compiler") is None))


#: The wider-scoped fixtures an `optimizing_compiler` test may use: they hold no results of
#: compiled programs (a wider fixture built by a marked test would hand optimised results to
#: unmarked tests, and the reverse)
_SHARED_OK = {"params", "tmp_path_factory", "worker_id", "testrun_uid"}


def _check_fixture_scopes(item):
    defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
    wide = sorted(n for n, d in defs.items()
                  if d and d[-1].scope != "function" and n not in _SHARED_OK)
    if wide:
        raise pytest.UsageError(f"{item.nodeid} is marked optimizing_compiler but uses the "
                                f"{'/'.join(wide)} fixture(s) of a wider scope (conftest.py)")


@pytest.fixture
def x64():
    """Run the test in float64 (the default elsewhere is float32)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="session")
def params():
    return je.paper_params()


def hand_set_network(dims=2, seed=1, width=6, depth=2, last=0.0):
    """A fresh network of the layer of `dims` (`LearnedFeedforward.for_dims`); `last` > 0 sets
    its last layer to uniform(-last, last) draws (0: untrained, the last layer zero)."""
    net = je.LearnedFeedforward.for_dims(dims, je.paper_params(), key=seed, width=width,
                                         depth=depth)
    if last:
        import equinox as eqx
        k1, k2 = jax.random.split(jax.random.PRNGKey(seed + 100))
        d = net.layers[-1]
        w = jax.random.uniform(k1, d.weight.shape, d.weight.dtype, -last, last)
        b = jax.random.uniform(k2, d.bias.shape, d.bias.dtype, -last, last)
        net = eqx.tree_at(lambda n: (n.layers[-1].weight, n.layers[-1].bias), net, (w, b))
    return net


def run_main(main, argv, capsys):
    """A command line's `main(argv)` run in this process: (exit code, stdout, stderr), the exit
    code also when argparse or the command exits with SystemExit."""
    capsys.readouterr()
    try:
        rc = main(list(argv))
    except SystemExit as e:
        rc = e.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def feasible_grid(nz=6, nphi=5, ntf=5, z=(-300.0, -30.0), phi=(-np.pi / 5, np.pi / 5),
                  tf=(8.0, 20.0), amax=12.0):
    """z0, phi0, tf of a grid over the default ranges, feasible ones only (6|z0|/tf^2 <= amax)."""
    Z, P, T = np.meshgrid(np.linspace(*z, nz), np.linspace(*phi, nphi), np.linspace(*tf, ntf),
                          indexing="ij")
    Z, P, T = Z.ravel(), P.ravel(), T.ravel()
    ok = 6 * np.abs(Z) / T**2 <= amax
    return Z[ok], P[ok], T[ok]


# --------------------------------------------------------------- distribution over xdist workers

#: Seconds each test module takes alone (measured on this 2-core machine, rounded): the
#: order in which whole modules are handed to the workers, heaviest first. Only the order of
#: the modules depends on it, never what runs; a module not listed counts 3 s a test.
MODULE_SECONDS = {
    "test_tuning.py": 150, "test_identification.py": 150, "test_divert.py": 120,
    "test_campaign.py": 100, "test_tuning3d.py": 130, "test_golden.py": 95,
    "test_simulate.py": 110, "test_adaptation.py": 75, "test_learned.py": 70,
    "test_learned3d.py": 60,
    "test_montecarlo.py": 50, "test_benchmarks.py": 60, "test_controller.py": 60,
    "test_stability.py": 55, "test_simulate3d.py": 50, "test_divert3d.py": 45,
    "test_cli.py": 45, "test_metrics.py": 35, "test_laws.py": 30, "test_linsolve.py": 25,
    "test_engine.py": 25, "test_linear.py": 20, "test_helicopter3d.py": 17,
    "test_emulator.py": 13, "test_metrics3d.py": 12, "test_spacecraft3d.py": 10,
    "test_inversion3d.py": 10, "test_package.py": 4, "test_gainsfile.py": 2,
    "test_helicopter.py": 4, "test_spacecraft.py": 4, "test_trajectory.py": 1,
    "test_params.py": 1, "test_kinematics.py": 1, "test_cli_inputs.py": 1,
    "test_jsonio.py": 1, "test_integrate.py": 1, "test_stability3d.py": 1,
    "test_reference3d.py": 1, "test_montecarlo3d.py": 90, "test_bound.py": 12, "test_catchup.py": 40,
}


def pytest_xdist_make_scheduler(config, log):
    """`-n N` (xdist's "load"): whole test modules go to one worker each, heaviest first, the
    next one to whichever worker is free (longest-processing-time first: the workers end
    within about the last module's time of each other). A module's tests then run in one
    process: they share its jit caches (traced programs, compiled ones) and its
    module-scoped fixtures, which per-test distribution ran again on every worker that got
    one of its tests. With fewer modules than two a worker, tests are handed out one by one
    (in collection order). JAXEMU_TEST_DIST=load restores xdist's per-test distribution; an
    explicit --dist other than load is left to xdist."""
    if config.getvalue("dist") != "load" or os.environ.get("JAXEMU_TEST_DIST") == "load":
        return None
    from xdist.scheduler import LoadFileScheduling

    class HeaviestModuleFirst(LoadFileScheduling):
        per_test = False

        def schedule(self):
            if self.collection is None and self.registered_collections:
                # fewer modules than two a worker (a run of one or two files): per test
                files = {n.split("::", 1)[0] for n in
                         next(iter(self.registered_collections.values()))}
                self.per_test = len(files) < 2 * len(self.nodes)
            super().schedule()

        def _split_scope(self, nodeid):
            return nodeid if self.per_test else super()._split_scope(nodeid)

        def _weight(self, scope):
            if self.per_test:
                return 0.0                       # collection order
            name = os.path.basename(scope)
            return MODULE_SECONDS.get(name, 3.0 * len(self.workqueue[scope]))

        def _assign_work_unit(self, node):
            best = max(self.workqueue, key=self._weight)
            self.workqueue.move_to_end(best, last=False)
            super()._assign_work_unit(node)

    return HeaviestModuleFirst(config, log)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """An xdist worker leaves at once when its run is over: its reports, the end of its session
    and its warnings have been sent to the controller (at sessionfinish), and what is left is
    freeing its compiled programs, which the controller waited for before printing the
    summary (docs/testing.md, "Timeouts, compile cache and layout", has what was measured).
    The worker's exit code is not the run's: the controller decides that from the reports."""
    if hasattr(config, "workerinput"):      # an xdist worker (not a pytest a test starts)
        import sys
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)


# ------------------------------------------------------------------ compile census (opt-in)

#: JAXEMU_COMPILE_CENSUS=DIR: every test process appends one JSON line per JAX compile-log
#: record (tracing, lowering, XLA compile with its time, persistent-cache hits, the program's
#: argument shapes) to DIR/<pid>.jsonl, tagged with the running test's node id. Off by default;
#: `python tests/_census.py DIR` sums it by program and by test (docs/testing.md, "Suite time").
_CENSUS = os.environ.get("JAXEMU_COMPILE_CENSUS")
if _CENSUS:
    import json as _json
    import logging as _logging
    import time as _time

    class _CensusHandler(_logging.Handler):
        test = "(collection)"

        def __init__(self):
            super().__init__(_logging.DEBUG)
            os.makedirs(_CENSUS, exist_ok=True)
            self.f = open(os.path.join(_CENSUS, f"{os.getpid()}.jsonl"), "a")

        def emit(self, record):
            try:
                msg = record.getMessage()
            except Exception:                      # noqa: BLE001
                return
            self.f.write(_json.dumps({"test": self.test, "t": _time.time(),
                                      "msg": msg[:600]}) + "\n")
            self.f.flush()

    _census = _CensusHandler()
    jax.config.update("jax_log_compiles", True)
    for _name in ("jax._src.dispatch", "jax._src.interpreters.pxla", "jax._src.pjit",
                  "jax._src.compiler"):
        _lg = _logging.getLogger(_name)
        _lg.addHandler(_census)
        _lg.propagate = False                      # not printed: the census file has it

    # named apart: a second module-level `pytest_runtest_setup` would replace the compiler
    # switch's above
    @pytest.hookimpl(tryfirst=True, specname="pytest_runtest_setup")
    def _census_setup(item):
        _census.test = item.nodeid + "::setup"

    @pytest.hookimpl(tryfirst=True, specname="pytest_runtest_call")
    def _census_call(item):
        _census.test = item.nodeid + "::call"

    @pytest.hookimpl(tryfirst=True, specname="pytest_runtest_teardown")
    def _census_teardown(item):
        _census.test = item.nodeid + "::teardown"
