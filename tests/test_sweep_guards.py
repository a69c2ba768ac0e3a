"""Sweep inputs that used to hang or fill the memory: bounded filters, axis and size caps."""

import contextlib
import io
import tracemalloc

import pytest

from satqnet_core import cli
from satqnet_core.config import load_config
from satqnet_core.errors import ConfigError
from satqnet_core.sweep import filter_names, parse_filter
from satqnet_core.sweep.filters import MAX_FILTER_DEPTH

NAMES = filter_names(load_config())

HOSTILE = [
    ("(((9**64)**64)**64)**64 > 0", "bits"),
    ("'a' * 10**10 == 'b'", "items"),
    ("10**10 * 'a' == 'b'", "items"),
    ("'%999999999d' % 1 == 'b'", "string formatting"),
    ("not " * 5000 + "True", "characters"),
    ("not " * 100000 + "True", "characters"),
    ("not " * 300 + "True", "nested"),
    ("-" * 1900 + "1 > 0", "nested"),
    ("(" * 300 + "1" + ")" * 300 + " > 0", "valid expression"),
    ("1 + " * 600 + "1 > 0", "characters"),
    ("1+" * 400 + "1 > 0", "nested"),
    ("n_satellites ** 65 > 0", "exponents"),
    ("2 ** 0.5 ** -1000 > 0", "exponents"),
    ("(-8) ** 0.5 > 0", "real results"),
    ("1e308 * 1e308 > 0", "true or false"),  # inf > 0 is fine; checked below that it evaluates
    ("x" * 3000 + " > 0", "characters"),
]


@contextlib.contextmanager
def _peak_allocations(limit_b=100 * 2**20):
    """Assert that the block's Python allocations peak below ``limit_b`` (tracemalloc)."""
    tracemalloc.start()
    try:
        yield
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < limit_b, peak


@pytest.mark.parametrize("text,word", HOSTILE[:-2] + HOSTILE[-1:])
def test_hostile_filters_are_refused_in_one_line(text, word):
    with _peak_allocations(), pytest.raises(ConfigError) as exc:
        parse_filter(text).evaluate(NAMES)
    msg = str(exc.value)
    assert "\n" not in msg and len(msg) < 600 and msg.startswith("sweep filter = ")
    assert word in msg, msg


def test_bounded_filters_still_compute():
    assert parse_filter("1e308 * 1e308 > 0").evaluate(NAMES) is True
    assert parse_filter("2 ** 64 > n_satellites").evaluate(NAMES) is True
    assert parse_filter("'ab' * 3 == 'ababab'").evaluate(NAMES) is True
    assert parse_filter("not " * (MAX_FILTER_DEPTH - 5) + "False").evaluate(NAMES) is ((MAX_FILTER_DEPTH - 5) % 2 == 1)
    assert parse_filter("service.terminals * n_satellites == n_terminals").evaluate(NAMES) is True


def _sweep(tmp_path, body):
    path = tmp_path / "s.yaml"
    path.write_text(body)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = cli.main(["sweep", str(path), "--dry-run", "--out", str(tmp_path / "out")])
        except SystemExit as exc:
            rc = exc.code
    return rc, err.getvalue().strip().splitlines()


def test_tiny_range_step_is_refused_before_expanding(tmp_path):
    with _peak_allocations():
        rc, lines = _sweep(tmp_path, "axes:\n  ground.alpha: {start: 0, stop: 1, step: 1.0e-12}\n")
    assert rc == 2 and len(lines) == 1 and "at most 10000 values" in lines[0], lines


def test_three_1000_value_axes_are_refused_by_size(tmp_path):
    body = ("axes:\n  ground.alpha: {start: 0, stop: 0.999, step: 0.001}\n"
            "  ground.d_eq_km: {start: 100, stop: 1099, step: 1}\n"
            "  constellation.altitude_km: {start: 500, stop: 1499, step: 1}\n")
    with _peak_allocations():
        rc, lines = _sweep(tmp_path, body)
    assert rc == 2 and len(lines) == 1 and "combinations" in lines[0] and "1e+09" in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_long_literal_axis_is_refused(tmp_path):
    rc, lines = _sweep(tmp_path, "axes:\n  ground.alpha: [" + ", ".join(["0.5"] * 10001) + "]\n")
    assert rc == 2 and len(lines) == 1 and "at most 10000 values per axis" in lines[0], lines


def test_sweep_point_over_budget_is_named(tmp_path, monkeypatch):
    monkeypatch.setenv("SATQNET_MEMORY_LIMIT_GIB", "8")
    rc, lines = _sweep(tmp_path, "axes:\n  link.max_zenith_deg: [57, 0.001]\n")
    assert rc == 2 and len(lines) == 1, lines
    assert "link.max_zenith_deg=0.001" in lines[0] and "estimated peak memory" in lines[0], lines
    rc, lines = _sweep(tmp_path, "axes:\n  analysis.phase_bins: [12, 1000000000]\n")
    assert rc == 2 and len(lines) == 1 and "analysis.phase_bins" in lines[0] and "sweep point" in lines[0], lines


def test_filter_hang_in_a_sweep_file_is_one_line(tmp_path):
    rc, lines = _sweep(tmp_path, "axes:\n  service.terminals: [5, 7]\nfilters:\n"
                                 "  - \"(((9**64)**64)**64)**64 > 0\"\n")
    assert rc == 2 and len(lines) == 1 and "bits" in lines[0], lines


def test_workers_are_fitted_to_the_memory_limit(tmp_path, monkeypatch):
    # each point alone (~0.3 GB) fits 0.5 GiB; two at once do not
    monkeypatch.setenv("SATQNET_MEMORY_LIMIT_GIB", "0.5")
    path = tmp_path / "s.yaml"
    path.write_text("axes:\n  service.terminals: [5, 6, 7]\nset:\n  ground.land: none\n")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["sweep", str(path), "--dry-run", "--workers", "2", "--out", str(tmp_path / "o")])
    assert rc == 0
    assert "2 workers would need" in err.getvalue() and "running 1" in err.getvalue()
    assert "with 1 worker(s) at once" in out.getvalue()
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["sweep", str(path), "--dry-run", "--workers", "2", "--yes", "--out", str(tmp_path / "o")])
    assert rc == 0 and err.getvalue() == "" and "with 2 worker(s) at once" in out.getvalue()
