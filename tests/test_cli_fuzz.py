"""Fuzzed ``satqnet`` argument vectors: never a traceback, exit 0 or 2, one line on error (issue 15).

Hypothesis draws argument vectors for every verb from the verb's options and
hostile values (``--set`` overrides of sizes and absurd floats, bad paths,
bad sweep files); ``cli.main`` runs in-process. Where an input is valid the
verb would start real work: the first heavy call (scenario, ground, sweep
run, report, bench, monitor) is replaced by one that raises :class:`Reached`,
which counts as an accepted input (exit 0). Everything before it (parsing,
config validation, the preflight budget, output-path checks) runs for real.
"""

import contextlib
import io

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from satqnet_core import cli

SMALL_YAML = """time: {horizon_s: 60}
analysis: {windows_s: [1, 60]}
constellation: {planes: 4, sats_per_plane: 4}
ground: {land: none, d_eq_km: 3000, row_spacing_deg: 30}
"""
SWEEPS = {
    "ok.yaml": "base: small.yaml\naxes:\n  service.terminals: [5, 7]\n",
    "step.yaml": "base: small.yaml\naxes:\n  ground.alpha: {start: 0, stop: 1, step: 1.0e-12}\n",
    "big.yaml": ("base: small.yaml\naxes:\n  ground.alpha: {start: 0, stop: 0.999, step: 0.001}\n"
                 "  ground.d_eq_km: {start: 100, stop: 1099, step: 1}\n"
                 "  link.max_zenith_deg: {start: 10, stop: 59.95, step: 0.05}\n"),
    "pow.yaml": "base: small.yaml\naxes:\n  service.terminals: [5]\nfilters: ['(((9**64)**64)**64)**64 > 0']\n",
    "mul.yaml": "base: small.yaml\naxes:\n  service.terminals: [5]\nfilters: [\"'a' * 10**10 == 'b'\"]\n",
    "not.yaml": "base: small.yaml\naxes:\n  service.terminals: [5]\nfilters: ['" + "not " * 5000 + "True']\n",
    "bad.yaml": "base: small.yaml\naxes: [1, 2\n",
    "latin1.yaml": b"name: caf\xe9\n",
    "keys.yaml": "base: small.yaml\naxes:\n  nope.key: [1]\n",
}


class Reached(BaseException):
    """Raised by the stubbed heavy calls: the input was accepted."""


def _reached(*args, **kwargs):
    raise Reached


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    (d / "small.yaml").write_text(SMALL_YAML)
    for name, text in SWEEPS.items():
        (d / name).write_bytes(text if isinstance(text, bytes) else text.encode())
    (d / "file.txt").write_text("not a directory")
    (d / "dir").mkdir()
    (d / "results").mkdir()
    (d / "nul.yaml").write_bytes(b"time: {horizon_s: 60}\x00\n")
    (d / "bin.yaml").write_bytes(bytes(range(256)))
    return d


@pytest.fixture
def stubbed(monkeypatch, workdir):
    """Heavy work replaced by :func:`_reached`; the working directory is the fuzz folder."""
    import satqnet_core.bench as bench
    import satqnet_core.report as report
    import satqnet_core.scenario as scenario
    import satqnet_core.sweep as sweep

    monkeypatch.chdir(workdir)
    monkeypatch.setenv("SATQNET_MEMORY_LIMIT_GIB", "8")
    monkeypatch.setattr(scenario.Scenario, "from_config", classmethod(lambda cls, cfg: _reached()))
    monkeypatch.setattr(scenario, "build_ground", _reached)
    monkeypatch.setattr(sweep, "run_sweep", _reached)
    monkeypatch.setattr(report, "write_report", _reached)
    monkeypatch.setattr(bench, "warm_up", _reached)
    try:
        import satqnet_ros.monitor as monitor

        monkeypatch.setattr(monitor, "run_monitor", _reached)
    except ImportError:
        pass
    return workdir


def run_main(argv):
    """(rc, stdout, stderr) of ``satqnet <argv>``; a stubbed heavy call counts as rc 0."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        except Reached:
            rc = 0
    return rc, out.getvalue(), err.getvalue()


def check(argv):
    rc, out, err = run_main(argv)
    assert "Traceback" not in err and "Traceback" not in out, (argv, err)
    assert rc in (0, 2), (argv, rc, err)
    if rc == 2:
        lines = err.strip().splitlines()
        errors = [ln for ln in lines if ": error: " in ln]
        assert len(errors) == 1 and lines[-1] == errors[0], (argv, err)
        assert lines[-1].startswith("satqnet"), (argv, err)
        # everything else on stderr is the preflight's time notice
        assert all(ln.startswith("satqnet ") and "estimated time" in ln for ln in lines[:-1]), (argv, err)
    return rc, err


KEYS = ["time.horizon_s", "time.step_s", "time.start_utc", "constellation.planes", "constellation.sats_per_plane",
        "constellation.altitude_km", "constellation.polar_fraction", "constellation.phasing",
        "constellation.shells", "ground.alpha", "ground.d_eq_km", "ground.row_spacing_deg",
        "ground.min_spacing_km", "ground.land", "ground.regions", "link.max_zenith_deg", "link.wavelength_nm",
        "link.beam_waist_m", "service.terminals", "service.policy", "analysis.windows_s",
        "analysis.thresholds", "analysis.phase_bins", "analysis.criteria", "traffic.cities", "nope.key",
        "time", "time.a.b.c"]
VALUES = ["0", "-1", "1", "2", "7", "12", "1e9", "1e12", "1e-4", "1e-12", "1e-320", "1e308", ".nan", ".inf",
          "-.inf", "[.nan]", "[.inf]", "[1, 60]", "[]", "[[0, 10, 0, 10]]", "[[0, 10, 0, .nan]]", "none",
          "snap", "bpc", "x", "", "{a: 1}", "[[[[1]]]]", "1" + "0" * 400, "1e-9", "1E9", "null", "true",
          "a\x00b", "caf\xe9", "[" * 50 + "]" * 50, "2026-13-01T00:00:00Z", "100000"]
PATHS = ["small.yaml", "file.txt", "dir", "missing.yaml", "/dev/null", "/dev/null/x", "/proc/version/x",
         "nul.yaml", "bin.yaml", "out/a/b", "results", ""]

set_arg = st.builds(lambda k, v: f"{k}={v}", st.sampled_from(KEYS), st.sampled_from(VALUES)) | st.text(max_size=30)
path = st.sampled_from(PATHS) | st.text(max_size=20)
number = st.sampled_from(["0", "1", "-3", "2", "1e9", "nan", "x", "", "0.5"])

COMMON = [st.tuples(st.just("--set"), set_arg), st.tuples(st.just("--config"), path), st.just(("--yes",))]
OPTIONS = {
    "run": COMMON + [st.tuples(st.just("--out"), path), st.just(("--quiet",)), st.just(("--no-plots",)),
                     st.just(("--force",))],
    "grid": COMMON + [st.tuples(st.just("--out"), path)],
    "sweep": COMMON + [st.tuples(st.just("--out"), path), st.tuples(st.just("--workers"), number),
                       st.tuples(st.just("--dask"), st.sampled_from(["nope", "udp://x", "tcp://"])),
                       st.just(("--dry-run",)), st.just(("--quiet",)), st.just(("--no-retry-failed",))],
    "report": [st.tuples(st.just("--out"), path), st.tuples(st.just("--criterion"), st.sampled_from(["city", "x"])),
               st.tuples(st.just("--window-s"), number), st.tuples(st.just("--dpi"), number),
               st.tuples(st.just("--budgets"), number)],
    "bench": COMMON + [st.tuples(st.just("--out"), path), st.tuples(st.just("--plot"), path),
                       st.just(("--quick",)), st.sampled_from([("engine",), ("scaling",), ("bogus",)])],
    "twin": COMMON + [st.tuples(st.just("--out"), path), st.just(("--processes",)),
                      st.tuples(st.just("--mode"), st.sampled_from(["lockstep", "realtime", "x"])),
                      st.tuples(st.just("--real-time-factor"), number),
                      st.tuples(st.just("--lookahead-s"), number)],
    "monitor": [st.tuples(st.just("--interval"), number), st.tuples(st.just("--count"), number),
                st.tuples(st.just("--timeout"), number), st.tuples(st.just("--namespace"), st.text(max_size=10))],
}
POSITIONAL = {"sweep": st.sampled_from(list(SWEEPS) + ["missing.yaml", "small.yaml", "dir", "nul.yaml"]),
              "report": st.sampled_from(["results", "dir", "missing", "file.txt"])}


@st.composite
def argv_for(draw, verb):
    argv = [verb]
    if verb in POSITIONAL and draw(st.integers(0, 9)) > 0:
        argv.append(draw(POSITIONAL[verb]))
    opts = draw(st.lists(st.one_of(OPTIONS[verb]), max_size=5))
    for opt in opts:
        argv.extend(opt)
    if verb in ("run", "grid", "bench", "twin") and "--config" not in argv and draw(st.booleans()):
        argv += ["--config", "small.yaml"]
    if draw(st.integers(0, 19)) == 0:
        argv.insert(draw(st.integers(0, len(argv))), draw(st.text(max_size=8)))
    return argv


all_argv = st.sampled_from(sorted(OPTIONS)).flatmap(argv_for)


@settings(max_examples=400, deadline=None,  # random, but fixed under CI (tests/conftest.py profiles)
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.filter_too_much])
@given(argv=all_argv)
def test_fuzzed_argument_vectors(stubbed, argv):
    rc, err = check(argv)
    event(f"{argv[0]} exit {rc}")


# The corpus (and the neighbours the fuzzing found), each ending in one line and exit 2.
CORPUS = [
    (["run", "--set", "analysis.windows_s=[.nan]"], "analysis.windows_s[0]"),
    (["run", "--set", "analysis.windows_s=[.inf]"], "analysis.windows_s[0]"),
    (["grid", "--set", "analysis.windows_s=[.inf]"], "analysis.windows_s[0]"),
    (["twin", "--set", "analysis.windows_s=[.nan]"], "analysis.windows_s[0]"),
    (["run", "--config", "bin.yaml"], "UTF-8"),
    (["run", "--set", "time." + ".".join(["a"] * 2000) + "=1"], "--set"),
    (["run", "--set", "link.wavelength_nm=1e-320"], "link.wavelength_nm"),
    (["run", "--set", "link.beam_waist_m=1e308"], "link.beam_waist_m"),
    (["run", "--set", "time.step_s=1e-320"], "time.step_s"),
    (["run", "--set", "constellation.altitude_km=1e308"], "constellation.altitude_km"),
    (["run", "--config", "small.yaml", "--out", "file.txt"], "--out"),
    (["run", "--config", "small.yaml", "--out", "/proc/version/x"], "--out"),
    (["grid", "--config", "small.yaml", "--out", "dir"], "--out"),
    (["run", "--set", "constellation.planes=1e9"], "estimated peak memory"),
    (["run", "--set", "constellation.planes=100000", "--set", "constellation.sats_per_plane=10000"],
     "estimated peak memory"),
    (["run", "--set", "ground.d_eq_km=0.01", "--set", "ground.min_spacing_km=0"], "ground (d_eq_km"),
    (["run", "--set", "ground.row_spacing_deg=1e-4"], "ground (d_eq_km"),
    (["run", "--set", "analysis.phase_bins=1e9"], "analysis.phase_bins"),
    (["run", "--set", "time.horizon_s=1e12"], "time.horizon_s"),
    (["run", "--set", "service.terminals=1e9"], "service.terminals"),
    (["run", "--set", "link.max_zenith_deg=0.001"], "estimated peak memory"),
    (["sweep", "pow.yaml", "--dry-run"], "sweep filter"),
    (["sweep", "mul.yaml", "--dry-run"], "sweep filter"),
    (["sweep", "not.yaml", "--dry-run"], "sweep filter"),
    (["sweep", "step.yaml", "--dry-run"], "at most 10000 values"),
    (["sweep", "big.yaml", "--dry-run"], "combinations"),
    (["sweep", "latin1.yaml"], "UTF-8"),
    (["sweep", "ok.yaml", "--out", "file.txt"], "--out"),
    (["report", "missing"], "RESULTS"),
    (["report", "results", "--out", "file.txt"], "--out"),
    (["bench", "--out", "dir"], "--out"),
    (["run", "--bogus"], "unrecognized arguments"),
    (["sweep", "ok.yaml", "--workers", "0"], "--workers"),
]


def _twin_installed():
    from importlib.metadata import entry_points

    return any(ep.name == "twin" for ep in entry_points(group="satqnet.verbs"))


@pytest.mark.parametrize("argv, word", CORPUS, ids=[" ".join(a)[:60] for a, _ in CORPUS])
def test_corpus(stubbed, argv, word):
    if argv[0] == "twin" and not _twin_installed():
        pytest.skip("satqnet_ros is not installed (its satqnet.verbs entry points)")
    rc, err = check(argv)
    assert rc == 2 and word in err, (argv, err)


def test_valid_vectors_reach_the_work(stubbed):
    """The stubs are reached (so the fuzzing above does test accepted inputs too)."""
    for argv in (["run", "--config", "small.yaml", "--out", "out/new"], ["grid", "--config", "small.yaml"],
                 ["sweep", "ok.yaml", "--out", "sw"], ["report", "results"]):
        with pytest.raises(Reached):
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                cli.main(argv)
