"""Run the whole digital twin: the four nodes in one process or in four.

``run_twin`` is what ``satqnet twin`` calls. In one process the four nodes
share one rclpy context and one executor (messages still go through DDS,
exactly as between processes). With ``processes=True`` the orbit,
link-service and connectivity nodes run as child processes
(``python -m satqnet_ros.<node> --ros-args --params-file ...``) and the
controller runs in this process, so the progress bar and the summary come
from it directly; every node is then its own OS process.

DDS stays on loopback unless the caller chose otherwise: this process and
its children get the environment of :func:`satqnet_ros.common.dds_environment`
(the shipped Fast DDS loopback profile; ``SATQNET_DDS=multihost`` for other
hosts); the domain is ``ROS_DOMAIN_ID`` as set by the caller.
"""

import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

__all__ = ["TwinResult", "StageExited", "PIPELINE_NODES", "node_parameters", "write_params_file", "node_command",
           "child_env", "stage_exit_text", "run_twin"]

PIPELINE_NODES = ("orbit_node", "link_service_node", "connectivity_node")


@dataclass
class TwinResult:
    """Outcome of one twin run."""

    summary: dict
    run_path: Path
    wall_s: float
    returncode: int


def node_parameters(config_file=None, overrides=(), controller=None, executor=None):
    """Parameters of each node, ``{node_name: {param: value}}``.

    Parameters
    ----------
    config_file : str or Path, optional
        Run config YAML ('' / None = the baseline).
    overrides : sequence of str
        ``key.path=value`` strings (``--set``).
    controller : dict, optional
        Extra controller parameters (mode, out_dir, ...).
    executor : str, optional
        ``executor`` parameter of the node executables.
    """
    common = {"config_file": str(config_file or "")}
    if executor:
        common["executor"] = executor
    if overrides:
        common["overrides"] = [str(s) for s in overrides]
    out = {name: dict(common, use_sim_time=True) for name in PIPELINE_NODES}
    out["controller_node"] = dict(common, **(controller or {}))
    return out


def write_params_file(path, params, namespace="/satqnet"):
    """Write a ROS 2 params YAML with one section per node (``<namespace>/<node>``)."""
    from .common import normalize_namespace

    namespace = normalize_namespace(namespace)
    doc = {f"{namespace}/{name}": {"ros__parameters": p} for name, p in params.items()}
    Path(path).write_text(yaml.dump(doc, Dumper=_NoAliasDumper, sort_keys=False))
    return Path(path)


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's params parser refuses YAML anchors/aliases."""

    def ignore_aliases(self, data):
        return True


def child_env(env=None):
    """Environment of a node process: packages importable, DDS on loopback (``common.dds_environment``)."""
    env = dict(os.environ if env is None else env)
    import satqnet_core

    import satqnet_ros

    roots = [str(Path(m.__file__).resolve().parents[1]) for m in (satqnet_ros, satqnet_core)]
    old = env.get("PYTHONPATH")
    env["PYTHONPATH"] = os.pathsep.join(roots + ([old] if old else []))
    from .common import apply_dds_environment

    return apply_dds_environment(env)


def node_command(name, params_file, python=None, namespace=None):
    """Command line of one node process (in ``namespace``, with its clock, when given)."""
    from .common import namespace_ros_args

    ns_args = namespace_ros_args(namespace) if namespace else []
    return [python or sys.executable, "-m", f"satqnet_ros.{name}", "--ros-args", "--params-file", str(params_file),
            *ns_args]


class StageExited(RuntimeError):
    """A node process of ``run_twin(processes=True)`` ended before the run did (one-line message)."""


def stage_exit_text(name, returncode):
    """``"orbit_node was killed by SIGKILL"`` / ``"... exited with status 2"``."""
    if returncode < 0:
        try:
            sig = signal.Signals(-returncode).name
        except ValueError:
            sig = f"signal {-returncode}"
        return f"{name} was killed by {sig}"
    return f"{name} exited with status {returncode}"


def _die_with_parent():
    """Child-side: get SIGTERM when the parent dies (Linux), so no node outlives its twin."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux/glibc: the parent's finally still stops them
        pass


def _stop(procs, timeout_s=10.0):
    # SIGTERM: a node still importing ends silently (SIGINT would print a KeyboardInterrupt
    # traceback there); a running one closes cleanly (satqnet_ros.shutdown)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run_twin(config_file=None, overrides=(), processes=False, out_dir=None, controller=None, progress=True,
             executor="events", attachments=(), namespace=None):
    """Run the twin to the horizon and return its summary.

    Parameters
    ----------
    config_file, overrides
        As for ``satqnet run``.
    processes : bool
        One OS process per node (else all four in this process).
    out_dir : str or Path, optional
        Run directory (default ``runs/<UTC timestamp>-<config hash>``).
    controller : dict, optional
        Extra controller parameters (``mode``, ``real_time_factor``,
        ``forecast``, ``lookahead_s``, ...).
    progress : bool
        tqdm bar in sim epochs on stderr.
    executor : {"events", "single"}
        rclpy executor of this process and of the node processes
        (``events``: rclpy's EventsExecutor, experimental in Jazzy).
    attachments : sequence of callable
        ``make(context) -> obj`` with ``obj.nodes`` (spun in this process's
        executor) and ``obj.close()`` (called at the end): the recorder, the
        viz node, the Foxglove server (``twin_extras.twin_attachments``).
        They are made before the pipeline nodes, so a bad one stops the run
        before it starts.
    namespace : str, optional
        The twin's namespace (default ``/satqnet``); any other one gets its
        own clock ``<namespace>/clock`` (:func:`satqnet_ros.common.clock_topic`).

    Raises
    ------
    StageExited
        A node process ended before the run (its name and signal or status).

    Returns
    -------
    TwinResult
    """
    from .common import apply_dds_environment

    apply_dds_environment()  # before rclpy.init: rcl reads the discovery range there
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions
    from tqdm import tqdm

    from .common import make_executor, namespace_ros_args, normalize_namespace
    from .connectivity_node import ConnectivityNode
    from .controller_node import ControllerNode
    from .link_service_node import LinkServiceNode
    from .orbit_node import OrbitNode
    from .shutdown import StopSignals

    ctrl = dict(controller or {})
    if out_dir is not None:
        ctrl["out_dir"] = str(out_dir)
    params = node_parameters(config_file, overrides, ctrl, executor)
    ns = normalize_namespace(namespace)
    remap = ["--ros-args", *namespace_ros_args(ns, with_ns=False)] if ns != "/satqnet" else None

    def overrides_of(name):
        out = []
        for key, value in params[name].items():
            if key == "overrides":
                out.append(Parameter(key, Parameter.Type.STRING_ARRAY, list(value)))
            else:
                out.append(Parameter(key, value=value))
        return out

    t0 = time.perf_counter()
    context = rclpy.Context()
    stop = StopSignals().__enter__()  # SIGINT sets a flag; raised below, outside rclpy's C++ executor
    rclpy.init(args=["satqnet_twin"], context=context, signal_handler_options=SignalHandlerOptions.NO)
    procs, nodes, tmp = [], [], None
    extras = []
    bar = None
    rc = 1
    try:
        for make in attachments:
            extras.append(make(context))
        if processes:
            tmp = tempfile.TemporaryDirectory(prefix="satqnet_twin_")
            pfile = write_params_file(Path(tmp.name) / "twin_params.yaml", params, ns)
            env = child_env()
            for name in PIPELINE_NODES:
                # a session of their own: a Ctrl-C in the terminal reaches this process only,
                # which then stops them (_stop)
                procs.append(subprocess.Popen(node_command(name, pfile, namespace=ns), env=env,
                                              preexec_fn=_die_with_parent, start_new_session=True))
        else:
            for name, cls in zip(PIPELINE_NODES, (OrbitNode, LinkServiceNode, ConnectivityNode)):
                nodes.append(cls(context=context, namespace=ns, cli_args=remap,
                                 parameter_overrides=overrides_of(name)))
        ctl = ControllerNode(context=context, namespace=ns, cli_args=remap,
                             parameter_overrides=overrides_of("controller_node"))
        nodes.append(ctl)
        ex = make_executor(executor, context)
        for n in nodes + [n for a in extras for n in a.nodes]:
            ex.add_node(n)
        bar = tqdm(total=ctl.n_epochs, desc="twin sim epochs", unit="epoch", disable=not progress,
                   mininterval=0.5, file=sys.stderr, dynamic_ncols=True)
        shown = 0
        while not ctl.done.done():
            if stop.signum is not None:
                raise KeyboardInterrupt
            ex.spin_once(timeout_sec=0.1)
            if ctl.epochs_done != shown:
                bar.update(ctl.epochs_done - shown)
                shown = ctl.epochs_done
            for name, p in zip(PIPELINE_NODES, procs):
                if p.poll() is not None and stop.signum is None:
                    raise StageExited(f"{stage_exit_text(name, p.returncode)} before the run ended")
        rc = int(ctl.done.result())
        drain_until = time.monotonic() + (0.5 if extras else 0.0)
        while time.monotonic() < drain_until:  # let recorders hear the last epoch's messages
            ex.spin_once(timeout_sec=0.05)
        summary, run_path = ctl.summary, ctl.run_path
    finally:
        if bar is not None:
            bar.close()
        for n in nodes:
            close = getattr(n, "close", None)
            if close is not None:
                close()
            n.destroy_node()
        for a in extras:
            a.close()
            for n in a.nodes:
                n.destroy_node()
        rclpy.try_shutdown(context=context)
        _stop(procs)
        if tmp is not None:
            tmp.cleanup()
        stop.__exit__(None, None, None)
    return TwinResult(summary=summary, run_path=run_path, wall_s=time.perf_counter() - t0, returncode=rc)

