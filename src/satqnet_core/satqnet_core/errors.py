"""Domain errors.

Every error a user can cause subclasses :class:`SatqnetError` (a ``ValueError``)
and carries the offending data, so the CLI and the ROS nodes can render one
readable line instead of a traceback (STYLE.md, skyfield ``errors.py``).
"""

__all__ = ["SatqnetError", "ConfigError"]


class SatqnetError(ValueError):
    """Base class of the errors a user's input can cause."""


class ConfigError(SatqnetError):
    """A configuration value outside its allowed range or of the wrong type.

    Parameters
    ----------
    key : str
        Dotted key path, e.g. ``"constellation.planes"`` (or a file/column
        reference such as ``"traffic.cities[row 12].lat"``).
    value : object
        The offending value as given.
    allowed : str
        Human-readable description of what is allowed, e.g. ``">= 1"``.
    """

    def __init__(self, key, value, allowed):
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(f"{key} = {value!r} is invalid: allowed {allowed}")
