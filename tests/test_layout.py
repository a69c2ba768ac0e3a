"""The package layout as a user meets it: the facade, the README's library example, the CLI's verbs.

Run without ROS where possible: the satqnet_ros verbs are checked both as
entry points (when the workspace is sourced) and as the one-line placeholder
a core-only environment gets.
"""

import os
import re
import subprocess
import sys
import types
from pathlib import Path

import pytest

import satqnet_core
from satqnet_core import cli
from satqnet_core.cli import plugins

REPO = Path(__file__).resolve().parents[1]
CORE_SRC = REPO / "src" / "satqnet_core"


def _python(code, env=None, cwd=REPO):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=cwd,
                          env=env)


def _core_only_env():
    """This environment without the ROS workspace: satqnet_core from the source tree only."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}
    env["PYTHONPATH"] = str(CORE_SRC)
    return env


def test_import_is_lazy():
    done = _python("import sys, satqnet_core; "
                   "print(sorted(m for m in sys.modules if m.startswith('satqnet_core') or m == 'numpy'))")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "['satqnet_core']"


def test_every_facade_name_resolves_to_its_module():
    assert len(set(satqnet_core.__all__)) == len(satqnet_core.__all__)
    for name in satqnet_core.__all__:
        value = getattr(satqnet_core, name)
        module = sys.modules[f"satqnet_core.{satqnet_core._EXPORTS[name]}"]
        assert value is getattr(module, name), name
    assert set(satqnet_core.__all__) <= set(dir(satqnet_core))
    with pytest.raises(AttributeError, match="no attribute 'load_configs'"):
        satqnet_core.load_configs  # noqa: B018


def test_facade_keeps_the_submodules_importable():
    from satqnet_core import config, sweep

    assert satqnet_core.load_config is config.load_config
    assert satqnet_core.run_sweep is sweep.run_sweep


def _readme_library_example():
    text = (REPO / "README.md").read_text()
    section = text[text.index("## As a library"):]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "README: no python block under 'As a library'"
    return match.group(1)


def test_readme_library_example_runs():
    code = _readme_library_example()
    assert "import satqnet_core as sq" in code
    done = _python(code)
    assert done.returncode == 0, done.stderr
    head = done.stdout.splitlines()[0]
    m = re.fullmatch(r"(\d+) satellites, (\d+) stations, 600 epochs: mean city-pair fraction (\S+)", head)
    assert m, head
    assert (int(m.group(1)), int(m.group(2))) == (300, 58)  # 30 x 10 satellites; the 58 stations of the patch
    assert 0.0 < float(m.group(3)) < 1.0
    assert "mean S = " in done.stdout  # the summary table follows


def _verbs(parser):
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return list(action.choices)


def test_core_verbs_are_registered_explicitly():
    verbs = _verbs(cli.build_parser())
    assert verbs[:5] == ["grid", "run", "sweep", "report", "bench"]
    assert [m.__name__.rsplit(".", 1)[1] for m in cli.VERBS] == verbs[:5]
    assert {"twin", "monitor"} <= set(verbs)


def test_shared_converters_stay_importable():
    from satqnet_core.cli import positive_float, positive_int
    from satqnet_core.cli.args import positive_float as pf

    assert positive_float is pf
    assert positive_int("3") == 3


def test_missing_ros_verbs_say_what_to_do():
    for verb in ("twin", "monitor"):
        done = subprocess.run([sys.executable, "-m", "satqnet_core.cli", verb, "--config", "x.yaml", "--processes"],
                              capture_output=True, text=True, timeout=120, env=_core_only_env(), cwd=REPO)
        assert done.returncode == 2
        assert done.stdout == ""
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1, done.stderr
        assert lines[0].startswith(f"satqnet {verb}: error: needs the ROS 2 package satqnet_ros")
        assert "source install/setup.bash" in lines[0]
    listing = subprocess.run([sys.executable, "-m", "satqnet_core.cli", "--help"], capture_output=True, text=True,
                             timeout=120, env=_core_only_env(), cwd=REPO)
    assert listing.returncode == 0
    assert "(needs satqnet_ros)" in listing.stdout


def test_core_verbs_still_refuse_unknown_arguments(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["grid", "--no-such-option"])
    assert exc.value.code == 2
    assert "unrecognized arguments: --no-such-option" in capsys.readouterr().err


def test_a_plugin_that_fails_to_load_is_reported_when_used(monkeypatch, capsys):
    class Broken:
        name = "twin"
        value = "satqnet_ros.verbs:register_twin"
        dist = types.SimpleNamespace(name="satqnet-ros")

        def load(self):
            raise ImportError("No module named 'satqnet_ros.verbs'")

    def extra(sub):
        p = sub.add_parser("hello", help="a plugin verb")
        p.set_defaults(func=lambda args: 7)

    class Hello:
        name = "hello"
        value = "example:register"
        dist = types.SimpleNamespace(name="example")

        def load(self):
            return extra

    monkeypatch.setattr(plugins.importlib.metadata, "entry_points",
                        lambda group: [Broken(), Hello()] if group == plugins.GROUP else [])
    assert cli.main(["hello"]) == 7
    assert cli.main(["twin", "--processes"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["satqnet twin: error: the verb from satqnet-ros (satqnet_ros.verbs:register_twin) failed to "
                   "load: ImportError: No module named 'satqnet_ros.verbs'"]
    assert cli.main(["monitor"]) == 2  # not provided by any entry point here: the placeholder
    assert "needs the ROS 2 package satqnet_ros" in capsys.readouterr().err


def _exit_worker(cfg, cities_bytes):
    os._exit(3)


def _echo(cfg, cities_bytes):
    return {"summary": cfg, "bytes": len(cities_bytes)}


def test_local_backend_reports_a_dead_worker_and_keeps_going():
    from satqnet_core.sweep.backends import LocalBackend

    point = types.SimpleNamespace(cfg={"k": 1}, config_hash="0" * 12, cost=1)
    backend = LocalBackend(1)
    try:
        fut = backend.submit(_exit_worker, point, b"")
        [(done, result)] = backend.completed([fut])
        assert done is fut
        assert result["error"]["type"] == "WorkerDied" and "status 3" in result["error"]["message"]
        fut = backend.submit(_echo, point, b"abc")  # a fresh worker replaces the dead one
        assert backend.completed([fut]) == [(fut, {"summary": {"k": 1}, "bytes": 3})]
    finally:
        backend.close()
