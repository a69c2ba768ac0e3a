"""Run directories: a finished run is never overwritten, concurrent runs get their own, bad --out is one line."""

import contextlib
import io
import json
import threading

import pytest

from satqnet_core import cli
from satqnet_core import run as run_mod
from satqnet_core.config import config_hash, load_config
from satqnet_core.results import RunDir, RunDirError, default_run_dir

SMALL = ["time.horizon_s=120", "analysis.windows_s=[1, 60]", "constellation.planes=12",
         "constellation.sats_per_plane=10", "ground.land=none", "ground.d_eq_km=900"]


def _main(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:
            rc = exc.code
    return rc, err.getvalue().strip().splitlines()


def _run(out, extra=(), flags=()):
    argv = ["run", "--out", str(out), "--quiet", "--no-plots", *flags]
    for s in SMALL + list(extra):
        argv += ["--set", s]
    return _main(argv)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "a"
    rc, lines = _run(out)
    assert rc == 0, lines
    return out


def test_finished_run_is_never_overwritten(finished):
    before = (finished / "summary.json").read_bytes()
    cfg_before = (finished / "config.resolved.yaml").read_bytes()
    rc, lines = _run(finished, ["constellation.planes=14"])
    assert rc == 2 and len(lines) == 1, lines
    assert "holds a finished run of config" in lines[0] and "--force" in lines[0]
    assert (finished / "summary.json").read_bytes() == before
    assert (finished / "config.resolved.yaml").read_bytes() == cfg_before
    assert not (finished / "INCOMPLETE").exists()


def test_force_replaces_and_an_interrupted_rerun_leaves_no_old_summary(finished, tmp_path, monkeypatch):
    import shutil

    out = tmp_path / "b"
    shutil.copytree(finished, out)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(run_mod, "run_config", interrupted)
    rc, lines = _run(out, ["constellation.planes=14"], ["--force"])
    assert rc == 130
    new_hash = config_hash(load_config(overrides=SMALL + ["constellation.planes=14"]))
    assert load_config(out / "config.resolved.yaml") and not (out / "summary.json").exists()
    assert config_hash(load_config(out / "config.resolved.yaml")) == new_hash
    assert not (out / "epochs.parquet").exists()
    assert (out / "INCOMPLETE").read_text().startswith("run interrupted")
    monkeypatch.undo()
    # an unfinished directory is resumed without --force
    rc, lines = _run(out, ["constellation.planes=14"])
    assert rc == 0, lines
    assert json.loads((out / "summary.json").read_text())["config_hash"] == new_hash
    assert not list(out.glob(".*tmp*")) and not (out / "INCOMPLETE").exists()


def test_foreign_directory_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    rc, lines = _run(tmp_path)
    assert rc == 2 and len(lines) == 1 and "notes.txt" in lines[0], lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize("kind", ["file", "under_file", "proc", "sys"])
def test_bad_out_is_one_line_exit_2(tmp_path, kind):
    f = tmp_path / "f"
    f.write_text("x")
    out = {"file": f, "under_file": f / "run", "proc": "/proc/version/run", "sys": "/sys/satqnet-run"}[kind]
    for verb in (["run", "--out", str(out)], ["sweep", "paper-lite", "--out", str(out)],
                 ["report", str(tmp_path), "--out", str(out)]):
        rc, lines = _main(verb + ["--set", "time.horizon_s=60", "--set", "analysis.windows_s=[1]"]
                          if verb[0] != "report" else verb)
        assert rc == 2 and len(lines) == 1 and "--out" in lines[0], (verb, lines)
        assert "Traceback" not in "\n".join(lines)
    rc, lines = _main(["grid", "--out", str(tmp_path)])
    assert rc == 2 and len(lines) == 1 and "a file path" in lines[0], lines


def test_concurrent_runs_in_the_same_second_get_distinct_directories(tmp_path):
    cfg = load_config(overrides=SMALL)
    paths, errors = [], []

    def claim():
        try:
            paths.append(default_run_dir(cfg, root=tmp_path))
        except Exception as exc:  # recorded, asserted below
            errors.append(exc)

    threads = [threading.Thread(target=claim) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(set(paths)) == 8
    assert all(p.is_dir() and p.name.split("-")[1].startswith(config_hash(cfg)) for p in paths)
    # each claimed directory is empty, so a RunDir takes it
    for p in paths:
        RunDir(p, cfg)


def test_summary_write_is_atomic(tmp_path, monkeypatch):
    import os

    cfg = load_config(overrides=SMALL)
    rd = RunDir(tmp_path / "r", cfg)
    rd.write_summary({"a": 1})
    real_replace = os.replace

    def crash(src, dst):
        raise KeyboardInterrupt  # dies between the temporary file and the rename

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        rd.write_summary({"a": 2})
    monkeypatch.setattr(os, "replace", real_replace)
    assert json.loads((rd.path / "summary.json").read_text()) == {"a": 1}
    with pytest.raises(RunDirError):
        RunDir(rd.path, cfg)  # finished (it has a summary): refused
