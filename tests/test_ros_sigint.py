"""Ctrl-C at a random moment: `satqnet twin` exits cleanly (0 or 130), in one and in four processes.

An outside subscriber (this test's probe) listens to the metrics and the
diagnostics the whole time. Every try sends SIGINT at a random moment of
start-up or run; the exit status must be 0 (the run had finished) or 130,
with no traceback and no C++ ``terminate``; when the controller said
anything on /diagnostics, its last status says ``done`` or ``interrupted``.
``SATQNET_SIGINT_TRIES`` sets the tries per mode (default 4; the issue's
check is 20).
"""

import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
pytest.importorskip("rclpy")
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from rosutil import spin_until  # noqa: E402

from satqnet_ros.twin import child_env  # noqa: E402

SMALL = ["time.horizon_s=1200", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
TRIES = int(os.environ.get("SATQNET_SIGINT_TRIES", "4"))
DEADLINE_S = 60.0  # bounds a broken test; measures nothing


@pytest.mark.parametrize("processes", [False, True], ids=["one process", "four processes"])
def test_sigint_at_random_moments_exits_cleanly(processes, tmp_path, rclpy_context):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import PointCloud2

    from satqnet_ros import common

    probe = rclpy.create_node("outside_subscriber", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(probe)
    metrics = []
    probe.create_subscription(PointCloud2, "/satqnet/metrics", metrics.append, common.QOS_TABLE)
    last = {}
    name = "satqnet: /satqnet/controller_node"
    probe.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda m: last.update({s.name: s.message for s in m.status}), 10)
    rng = random.Random(os.getpid())
    outcomes = []
    try:
        for i in range(TRIES):
            last.pop(name, None)
            cmd = [sys.executable, "-c", "from satqnet_core.cli import main; raise SystemExit(main())", "twin",
                   *[a for s in SMALL for a in ("--set", s)], "--out", str(tmp_path / f"run{i}"), "--quiet"]
            if processes:
                cmd.append("--processes")
            proc = subprocess.Popen(cmd, env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                    text=True)
            delay_s = rng.uniform(0.5, 8.0)
            spin_until(ex, lambda: proc.poll() is not None, delay_s)
            proc.send_signal(signal.SIGINT)
            try:
                err = proc.communicate(timeout=DEADLINE_S)[1]
            except subprocess.TimeoutExpired:
                proc.kill()
                err = proc.communicate()[1]
                pytest.fail(f"try {i}: no exit {DEADLINE_S} s after SIGINT at {delay_s:.1f} s")
            spin_until(ex, lambda: False, 0.5)  # the last diagnostics land
            outcomes.append((round(delay_s, 1), proc.returncode, last.get(name, "")))
            (tmp_path / f"try{i}.err").write_text(err)
            tail = "\n".join(line for line in err.splitlines() if not line.startswith("["))[-3000:]
            # -2: SIGINT during the interpreter's exit after a finished run (Python has
            # restored the default action by then); a shell reports it as 130 too
            finished = (tmp_path / f"run{i}" / "summary.json").is_file()
            assert proc.returncode in (0, 130) or (proc.returncode == -2 and finished), (i, delay_s, tail)
            assert "Traceback" not in err and "terminate called" not in err, (i, delay_s, tail)
            if name in last:
                assert last[name].startswith(("done", "interrupted")), (i, last[name])
            time.sleep(0.2)
    finally:
        ex.shutdown()
        probe.destroy_node()
    print("\nSIGINT tries (delay s, exit status, last diagnostic):", outcomes)
