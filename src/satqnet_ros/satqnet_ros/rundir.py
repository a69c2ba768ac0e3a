"""Run directories of the twin: unique, named after the twin, never overwritten.

A twin's default run directory is ``runs/<UTC timestamp>-<config hash>-<namespace>``
(``/satqnet`` -> ``satqnet``, ``/lab/twin2`` -> ``lab-twin2``), so two twins
with one config started in the same second still get two directories. A
directory is *claimed* by creating it (``mkdir`` is atomic): if the name is
taken, ``-2``, ``-3``, ... is appended.
An ``out_dir`` the user names explicitly must be new or empty; a finished
or foreign run is refused, not overwritten.
"""

import os
from pathlib import Path

from satqnet_core.errors import ConfigError
from satqnet_core.results import RunDir, run_dir_name

from .common import normalize_namespace

__all__ = ["namespace_tag", "twin_run_dir", "claim_run_dir", "check_out_dir"]

_MAX_SUFFIX = 10000


def namespace_tag(namespace):
    """File-name form of a namespace: ``/lab/twin2`` -> ``lab-twin2``."""
    return normalize_namespace(namespace).strip("/").replace("/", "-")


def twin_run_dir(cfg, namespace=None, root="runs"):
    """``<root>/<UTC timestamp>-<config hash>-<namespace tag>`` (not yet claimed)."""
    return Path(root) / f"{run_dir_name(cfg)}-{namespace_tag(namespace)}"


# What the twin's own attachments (``satqnet twin --record``) write into its run
# directory before the controller takes it: such a directory still counts as new.
ATTACHMENT_FILES = frozenset(RunDir.COMPANIONS)


def _is_empty_dir(path):
    """A directory holding nothing, or nothing but the twin's attachment files."""
    try:
        return path.is_dir() and all(p.name in ATTACHMENT_FILES and p.is_file() for p in path.iterdir())
    except OSError:
        return False


def claim_run_dir(path, reuse_empty=False):
    """Create and return ``path``, or the first free ``path-N``.

    Parameters
    ----------
    path : str or Path
    reuse_empty : bool
        Take ``path`` itself if it is an empty directory (one the user made,
        or one claimed before and handed on); else only a name this call
        creates counts, so concurrent claims never share a directory.

    Raises
    ------
    ConfigError
        The parent cannot be created or written.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("out_dir", str(path), f"a writable directory ({exc.strerror})") from None
    for i in range(1, _MAX_SUFFIX):
        cand = path if i == 1 else path.with_name(f"{path.name}-{i}")
        try:
            os.mkdir(cand)
            return cand
        except FileExistsError:
            if reuse_empty and i == 1 and _is_empty_dir(cand):
                return cand
        except OSError as exc:
            raise ConfigError("out_dir", str(cand), f"a writable directory ({exc.strerror})") from None
    raise ConfigError("out_dir", str(path), f"a name with fewer than {_MAX_SUFFIX} runs beside it")


def check_out_dir(path):
    """Refuse an explicit run directory that holds anything (a finished run is never overwritten)."""
    path = Path(path)
    if path.exists() and not _is_empty_dir(path):
        what = "a finished run" if (path / "summary.json").is_file() else "a file or a non-empty directory"
        raise ConfigError("out_dir", str(path), f"a new or empty directory: it is {what}, which is never "
                          "overwritten (choose another, or leave it empty for a unique default)")
    return path
