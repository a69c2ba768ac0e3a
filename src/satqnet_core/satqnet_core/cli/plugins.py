"""Verbs contributed by other packages: the ``satqnet.verbs`` entry-point group.

A package adds a verb by declaring, in its setup.py,
``entry_points={"satqnet.verbs": ["NAME = module:register"]}``, where
``register(subparsers)`` adds the verb's parser and sets its ``func`` (the
same contract as the core verbs of :data:`satqnet_core.cli.VERBS`). This is
how ROS 2 packages add ``ros2`` verbs through the ``ros2cli.command`` group:
satqnet_ros contributes ``twin`` and ``monitor`` and satqnet_core never
imports ROS code. ``importlib.metadata`` finds the entry points of an
installed distribution; for the colcon workspace that is the egg-info that
``colcon build --symlink-install`` writes under ``build/satqnet_ros``, on the
path once ``install/setup.bash`` is sourced.

The verbs of :data:`EXPECTED` are listed even where their package is
missing, so ``satqnet --help`` always shows every verb; running one then
prints what to do and exits 2. A verb whose entry point fails to load is
listed too, and running it prints the error.
"""

import importlib.metadata
import sys

__all__ = ["GROUP", "EXPECTED", "register_plugins"]

GROUP = "satqnet.verbs"
# verb -> (package that provides it, one-line help)
EXPECTED = {
    "twin": ("satqnet_ros", "run the ROS 2 digital twin (lockstep sim time) and write a run directory"),
    "monitor": ("satqnet_ros", "print live metrics and waits of a running twin"),
    "record": ("satqnet_ros", "record every topic of a running twin into an MCAP file"),
    "replay": ("satqnet_ros", "republish an MCAP recording of the twin, its /clock included"),
    "view": ("satqnet_ros", "a browser view of the live twin or of an MCAP recording"),
}
_WORKSPACE_HINT = ("build and source the ROS 2 workspace: colcon build --symlink-install --base-paths src "
                   "&& source install/setup.bash")


def _unavailable(name, help_text, message):
    """A verb that only says why it cannot run: any arguments, one line on stderr, exit 2."""

    def cmd(args):
        print(f"satqnet {name}: error: {message}", file=sys.stderr)
        return 2

    return name, help_text, cmd


def register_plugins(subparsers):
    """Add the verbs of the ``satqnet.verbs`` entry points (and :data:`EXPECTED` placeholders).

    Returns
    -------
    list of str
        The verb names added, in the order of the help listing.
    """
    found = {}
    for ep in importlib.metadata.entry_points(group=GROUP):
        found.setdefault(ep.name, ep)  # one distribution per verb name; duplicates are the same egg twice
    added, unavailable = [], []
    # The expected verbs in their order, then any others by name.
    for name in sorted(found, key=lambda n: (list(EXPECTED).index(n) if n in EXPECTED else len(EXPECTED), n)):
        ep = found[name]
        try:
            register = ep.load()
        except Exception as exc:  # shown when the verb is used, so --help and the other verbs still work
            package = ep.dist.name if ep.dist is not None else ep.value.split(".")[0]
            help_text = EXPECTED.get(name, (package, f"verb from {package}"))[1] + " (failed to load)"
            unavailable.append(_unavailable(name, help_text, f"the verb from {package} ({ep.value}) failed to "
                                                             f"load: {type(exc).__name__}: {exc}"))
            continue
        register(subparsers)
        added.append(name)
    for name, (package, help_text) in EXPECTED.items():
        if name not in found:
            unavailable.append(_unavailable(name, f"{help_text} (needs {package})",
                                            f"needs the ROS 2 package {package}, which is not installed here; "
                                            f"{_WORKSPACE_HINT}"))
    for name, help_text, cmd in unavailable:
        p = subparsers.add_parser(name, help=help_text, add_help=False, description=help_text)
        # main() lets this verb's arguments through: whatever they are, the answer is the one line.
        p.set_defaults(func=cmd, accepts_any_arguments=True)
        added.append(name)
    return added
