"""No socket of the twin binds a non-loopback address.

The four-process twin (``satqnet twin --processes``) runs a short horizon
while this test's own rclpy node (the probe) joins its domain; every socket
of every process of the twin and of the probe is read from /proc (fd socket
inodes joined with /proc/<pid>/net/{tcp,udp,raw}{,6}) over the whole run.
Each one must be bound to 127.0.0.1 or ::1 (unix sockets and shared memory
are not in those tables and are fine). The probe must also discover the four
nodes, so the loopback profile is shown to carry discovery, not just to
silence it.

The policy of the environment (``satqnet_ros.common.dds_environment``) is
tested without DDS below.
"""

import ipaddress
import os
import pathlib
import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy")
REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from satqnet_core.errors import ConfigError  # noqa: E402
from satqnet_ros.common import DDS_PROFILE_NAME, dds_environment, loopback_profile_path  # noqa: E402

SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
NODES = {"orbit_node", "link_service_node", "connectivity_node", "controller_node"}
# Bounds a broken test (start-up of four processes on 2 shared cores included); measures nothing.
DEADLINE_S = 240.0
_TABLES = ("tcp", "tcp6", "udp", "udp6", "raw", "raw6")
LOOPBACK = {ipaddress.ip_address("127.0.0.1"), ipaddress.ip_address("::1")}

linux_only = pytest.mark.skipif(not pathlib.Path("/proc/self/net/udp").exists(), reason="reads /proc (Linux)")


def _hex_address(text):
    """``'0100007F:1F40'`` (a /proc/net row field) -> (ip_address, port)."""
    addr, port = text.split(":")
    raw = bytes.fromhex(addr)
    # the kernel prints each 32-bit word of the address in host (little-endian) order
    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    return ipaddress.ip_address(raw), int(port, 16)


def _socket_table(pid):
    """``{inode: (table, local (ip, port), remote (ip, port))}`` of the network namespace of ``pid``."""
    out = {}
    for table in _TABLES:
        try:
            lines = pathlib.Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            out[int(f[9])] = (table, _hex_address(f[1]), _hex_address(f[2]))
    return out


def process_sockets(pid):
    """Internet sockets of process ``pid``: ``[(table, (ip, port), (ip, port))]`` ([] if it is gone)."""
    inodes = set()
    try:
        fds = list(pathlib.Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return []
    for fd in fds:
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    table = _socket_table(pid)
    return [table[i] for i in sorted(inodes) if i in table]


def descendants(pid):
    """``pid`` and every live process below it."""
    children = {}
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        ppid = int(text.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children.get(p, [])
    return out


def _cmdline(pid):
    try:
        return pathlib.Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
    except OSError:
        return "?"


@linux_only
def test_hex_address_reads_proc_net_rows():
    assert _hex_address("0100007F:1F40") == (ipaddress.ip_address("127.0.0.1"), 8000)
    assert _hex_address("00000000000000000000000001000000:0035") == (ipaddress.ip_address("::1"), 53)
    assert _hex_address("00000000:0000") == (ipaddress.ip_address("0.0.0.0"), 0)


@linux_only
def test_process_sockets_sees_a_wildcard_bind():
    # the reader itself must be able to fail: a socket on 0.0.0.0 shows up as such
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", 0))
        port = s.getsockname()[1]
        seen = process_sockets(os.getpid())
    assert ("udp", (ipaddress.ip_address("0.0.0.0"), port), (ipaddress.ip_address("0.0.0.0"), 0)) in seen


@linux_only
def test_four_process_twin_and_a_probe_bind_only_loopback(tmp_path, rclpy_context, ros_domain_id):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    probe = rclpy.create_node("dds_loopback_probe", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(probe)
    out = tmp_path / "run"
    # realtime at 10x: the run lasts ~12 s of wall time, long enough to be sampled
    cmd = [sys.executable, "-m", "satqnet_core.cli", "twin", "--processes", "--mode", "realtime",
           "--real-time-factor", "10", *[a for s in SMALL for a in ("--set", s)], "--out", str(out), "--quiet"]
    log = open(tmp_path / "twin.log", "w")
    twin = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    log.close()
    seen = {}  # (pid, table, local, remote) -> cmdline
    twin_pids = set()
    nodes_seen = set()
    try:
        deadline = time.monotonic() + DEADLINE_S
        while twin.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
            nodes_seen |= {n for n, _ns in probe.get_node_names_and_namespaces()}
            pids = descendants(twin.pid)
            twin_pids |= {p for p in pids if process_sockets(p)}
            for pid in [*pids, os.getpid()]:
                for table, local, remote in process_sockets(pid):
                    seen.setdefault((pid, table, local, remote), _cmdline(pid))
            time.sleep(0.1)
    finally:
        if twin.poll() is None:
            twin.kill()
        twin.wait()
        ex.shutdown()
        probe.destroy_node()
    text = (tmp_path / "twin.log").read_text()
    assert twin.returncode == 0, text
    assert (out / "summary.json").is_file()
    assert NODES <= nodes_seen, f"probe discovered {sorted(nodes_seen)}"
    # the controller's process and the three node processes, each with its DDS sockets
    assert len(twin_pids) >= 4, {p: _cmdline(p) for p in twin_pids}
    assert any(pid == os.getpid() for pid, *_ in seen), "the probe's own sockets were not listed"
    offenders = [f"pid {pid} ({cmd[:80]}): {table} {local[0]}:{local[1]} -> {remote[0]}:{remote[1]}"
                 for (pid, table, local, remote), cmd in sorted(seen.items(), key=str)
                 if local[0] not in LOOPBACK or (remote[1] != 0 and remote[0] not in LOOPBACK)]
    assert not offenders, "non-loopback sockets:\n" + "\n".join(offenders)


def test_loopback_is_the_default_and_replaces_localhost(monkeypatch):
    shipped = str(loopback_profile_path())
    assert pathlib.Path(shipped).name == DDS_PROFILE_NAME
    want = {"FASTRTPS_DEFAULT_PROFILES_FILE": shipped, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
            "ROS_LOCALHOST_ONLY": None}
    assert dds_environment({}) == want
    # LOCALHOST would make rmw_fastrtps add an unrestricted UDP transport: replaced, as is ROS_LOCALHOST_ONLY
    assert dds_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOCALHOST_ONLY": "1"}) == want
    assert dds_environment({"SATQNET_DDS": "loopback", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) == want


def test_a_profile_of_the_users_rules_alone():
    assert dds_environment({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml",
                            "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) == {}


def test_multihost_drops_the_loopback_profile():
    shipped = str(loopback_profile_path())
    assert dds_environment({"SATQNET_DDS": "multihost", "FASTRTPS_DEFAULT_PROFILES_FILE": shipped,
                            "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}) == {
        "FASTRTPS_DEFAULT_PROFILES_FILE": None, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert dds_environment({"SATQNET_DDS": "multihost", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}) == {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert dds_environment({"SATQNET_DDS": "multihost", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) == {}


def test_an_unknown_mode_is_one_clear_error():
    with pytest.raises(ConfigError, match=r"SATQNET_DDS = 'lan' is invalid: allowed loopback \| multihost"):
        dds_environment({"SATQNET_DDS": "lan"})


def test_twin_children_get_the_loopback_environment(monkeypatch):
    from satqnet_ros.twin import child_env

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    env = child_env()
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(loopback_profile_path())
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
