"""Several twins on one domain: a namespace and a clock of their own, run directories never shared.

The default twin (``/satqnet``) keeps the global ``/clock``; a twin in any
other namespace runs on ``<namespace>/clock``, every node remapped, so two
twins started side by side in four processes each both reproduce the batch
summary. Run directories carry the namespace and are claimed atomically.
"""

import json
import pathlib
import subprocess
import sys

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
pytest.importorskip("rclpy")
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from satqnet_core.config import load_config  # noqa: E402
from satqnet_core.engine import run_trace  # noqa: E402
from satqnet_core.errors import ConfigError  # noqa: E402
from satqnet_core.results import summarize  # noqa: E402
from satqnet_core.scenario import Scenario  # noqa: E402
from satqnet_ros.common import clock_topic, namespace_ros_args, normalize_namespace  # noqa: E402
from satqnet_ros.rundir import check_out_dir, claim_run_dir, twin_run_dir  # noqa: E402
from satqnet_ros.twin import child_env, node_command, node_parameters, write_params_file  # noqa: E402

SMALL = ["time.horizon_s=90", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
NODES = ("orbit_node", "link_service_node", "connectivity_node", "controller_node")
DEADLINE_S = 180.0  # bounds a broken test (8 processes on 2 shared cores); measures nothing


def test_namespaces_and_their_clocks():
    assert normalize_namespace(None) == normalize_namespace("satqnet") == "/satqnet"
    assert normalize_namespace("twin2/") == "/twin2"
    assert clock_topic("/satqnet") == "/clock"
    assert clock_topic("lab/twin2") == "/lab/twin2/clock"
    assert namespace_ros_args("/satqnet") == ["-r", "__ns:=/satqnet"]
    assert namespace_ros_args("twin2", with_ns=False) == ["-r", "/clock:=/twin2/clock"]
    for bad in ("/", "/2twin", "/a b", "/a//b"):
        with pytest.raises(ConfigError, match="namespace"):
            normalize_namespace(bad)


def test_run_directories_are_unique_and_never_overwritten(tmp_path):
    cfg = load_config(None, SMALL)
    a = twin_run_dir(cfg, "/satqnet", root=tmp_path)
    b = twin_run_dir(cfg, "/lab/twin2", root=tmp_path)
    assert a.name.endswith("-satqnet") and b.name.endswith("-lab-twin2")
    first = claim_run_dir(a)
    second = claim_run_dir(a)  # the same name in the same second: a suffix, not the same directory
    assert first == a and second == a.with_name(a.name + "-2")
    assert claim_run_dir(a, reuse_empty=True) == first  # an explicit, empty out_dir is taken
    (first / "summary.json").write_text("{}")
    with pytest.raises(ConfigError, match="finished run"):
        check_out_dir(first)
    assert claim_run_dir(a, reuse_empty=True) == a.with_name(a.name + "-3")


def test_two_namespaced_twins_in_four_processes_each_match_the_batch(tmp_path, ros_domain_id):
    cfg = load_config(None, SMALL)
    scenario = Scenario.from_config(cfg)
    batch = summarize(run_trace(scenario), cfg, scenario.counts())
    env = child_env()
    procs = {}
    try:
        for ns in ("/satqnet", "/twin2"):
            tag = ns.strip("/")
            params = node_parameters(None, SMALL, {"out_dir": str(tmp_path / f"run_{tag}")})
            pfile = write_params_file(tmp_path / f"{tag}.yaml", params, ns)
            for name in NODES:
                log = open(tmp_path / f"{tag}.{name}.log", "w")
                procs[ns, name] = subprocess.Popen(node_command(name, pfile, namespace=ns), env=env,
                                                   stdout=subprocess.DEVNULL, stderr=log)
                log.close()
        for ns in ("/satqnet", "/twin2"):
            ctl = procs[ns, "controller_node"]
            ctl.wait(timeout=DEADLINE_S)
            assert ctl.returncode == 0, (tmp_path / f"{ns.strip('/')}.controller_node.log").read_text()
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
            p.wait()
    for tag in ("satqnet", "twin2"):
        summary = json.loads((tmp_path / f"run_{tag}" / "summary.json").read_text())
        assert {k: v for k, v in summary.items() if k not in ("timing", "integrity")} == batch, tag
        # no epoch held; a clock resend under load is recovery, not a difference (the summary is equal)
        assert summary["timing"]["dropped_epochs"] == 0 and summary["integrity"]["held"] == 0, tag
    assert "/twin2/clock" in " ".join(procs["/twin2", "orbit_node"].args)


def test_twin_verb_refuses_a_finished_run_directory(tmp_path, capsys):
    from satqnet_core.cli import main

    out = tmp_path / "done"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    assert main(["twin", *[a for s in SMALL for a in ("--set", s)], "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "out_dir" in err[0] and "never overwritten" in err[0]
    assert (out / "summary.json").read_text() == "{}"
