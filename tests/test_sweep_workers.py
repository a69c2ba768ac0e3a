"""Sweep workers: a worker killed with -9 loses its own configuration only, and a rerun retries it."""

import os
import signal

import pytest

from satqnet_core.config import config_hash, load_config
from satqnet_core.run import run_config
from satqnet_core.sweep import read_results, runner
from satqnet_core.sweep.backends import LocalBackend
from satqnet_core.sweep.spec import SweepPoint

SMALL = ["time.horizon_s=240", "analysis.windows_s=[1, 60]", "constellation.sats_per_plane=12",
         "ground.land=none", "ground.d_eq_km=900"]


def _point(planes):
    cfg = load_config(overrides=SMALL + [f"constellation.planes={planes}"])
    return SweepPoint(config_hash=config_hash(cfg), cfg=cfg, blocks=["main"], values={"constellation.planes": planes})


@pytest.fixture(scope="module")
def points():
    return [_point(p) for p in (20, 24, 28, 32)]


def test_killed_worker_fails_only_its_configuration(points):
    backend = LocalBackend(2)
    try:
        victim = backend.submit(runner._task, points[0], None)
        other = backend.submit(runner._task, points[1], None)
        os.kill(backend.worker_pid(victim), signal.SIGKILL)
        results = {}
        while len(results) < 2:
            for fut, res in backend.completed([f for f in (victim, other) if f not in results]):
                results[fut] = res
        err = results[victim]["error"]
        assert err["type"] == "WorkerDied" and "SIGKILL" in err["message"]
        assert results[other]["summary"] == run_config(points[1].cfg).summary
        # the dead worker was replaced: the backend still runs configurations
        again = backend.submit(runner._task, points[0], None)
        [(fut, res)] = backend.completed([again])
        assert fut is again and res["summary"] == run_config(points[0].cfg).summary
    finally:
        backend.close()


class _KillFirst(LocalBackend):
    """A LocalBackend whose first configuration's worker is killed with -9 as soon as it starts."""

    killed = []

    def submit(self, task, point, cities_bytes):
        handle = super().submit(task, point, cities_bytes)
        if not self.killed:
            self.killed.append(point.config_hash)
            os.kill(self.worker_pid(handle), signal.SIGKILL)
        return handle


def test_sweep_with_a_killed_worker_loses_one_configuration_and_a_rerun_completes(tmp_path, points, monkeypatch):
    monkeypatch.setattr(runner, "LocalBackend", _KillFirst)
    _KillFirst.killed.clear()
    out = tmp_path / "sweep"
    outcome = runner.run_sweep(points, out, workers=2, progress=False)
    assert (outcome.done, outcome.failed) == (len(points) - 1, 1)
    assert outcome.failed_hashes == _KillFirst.killed
    store = runner.ResultStore(out)
    assert [p.config_hash for p in points if store.has_error(p.config_hash)] == _KillFirst.killed
    assert all(store.is_done(p.config_hash) for p in points if p.config_hash not in _KillFirst.killed)
    # the rerun semantics are unchanged: the failed configuration is retried, the others skipped
    monkeypatch.setattr(runner, "LocalBackend", LocalBackend)
    again = runner.run_sweep(points, out, workers=2, progress=False)
    assert (again.done, again.skipped, again.failed) == (1, len(points) - 1, 0)
    df = read_results(out)
    assert sorted(set(df["series"]["config_hash"])) == sorted(p.config_hash for p in points)
    assert df["errors"].empty


def _children(pid):
    """Pids whose parent is ``pid`` (from /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d))
    return out


def test_kill_minus_9_of_a_sweep_worker_from_outside(tmp_path):
    """`satqnet sweep` with 2 workers; one worker killed with -9: at most its own configuration fails."""
    import subprocess
    import sys
    import time

    import yaml

    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump({"time": {"horizon_s": 1800}, "analysis": {"windows_s": [1, 60]},
                                    "constellation": {"sats_per_plane": 12},
                                    "ground": {"land": "none", "d_eq_km": 900}}))
    sweep = tmp_path / "s.yaml"
    sweep.write_text(yaml.safe_dump({"name": "k", "base": str(base),
                                     "axes": {"constellation.planes": [20, 22, 24, 26, 28, 30]}}))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "satqnet_core.cli", "sweep", str(sweep), "--out", str(out),
                             "--workers", "2", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    killed = None
    try:
        # Deadline bounds a broken test; it measures nothing.
        deadline = time.monotonic() + 300
        while killed is None and time.monotonic() < deadline and proc.poll() is None:
            workers = [w for c in _children(proc.pid) for w in _children(c)]
            if len(workers) >= 2:
                time.sleep(0.5)  # both busy with a configuration
                killed = workers[0]
                os.kill(killed, signal.SIGKILL)
            time.sleep(0.05)
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert killed is not None, stderr
    assert "Traceback" not in stderr
    from satqnet_core.sweep import expand_sweep, load_sweep

    store = runner.ResultStore(out)
    points = expand_sweep(load_sweep(sweep))
    failed = [p for p in points if store.has_error(p.config_hash)]
    done = [p for p in points if store.is_done(p.config_hash)]
    # a process pool would have failed both configurations in flight
    assert len(failed) <= 1 and len(done) + len(failed) == len(points), (stdout, stderr)
    assert proc.returncode == (1 if failed else 0), (stdout, stderr)
    if failed:
        err = read_results(out)["errors"]
        assert list(err["error_type"]) == ["WorkerDied"] and "SIGKILL" in err["error"].iloc[0]
