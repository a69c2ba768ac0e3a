"""Domain errors.

Every error a user can cause subclasses :class:`SatqnetError` (a ``ValueError``)
and carries the offending data, so the CLI and the ROS nodes can render one
readable line instead of a traceback (STYLE.md, skyfield ``errors.py``).
"""

import reprlib

__all__ = ["SatqnetError", "ConfigError"]

# Long or deeply nested values (a 200,000-character CSV cell, a list nested
# 2000 levels) are shown shortened, so the message stays one readable line.
_SHOW = reprlib.Repr()
_SHOW.maxstring = _SHOW.maxother = 120
_SHOW.maxlist = _SHOW.maxtuple = _SHOW.maxdict = _SHOW.maxset = 8
_SHOW.maxlevel = 4
_KEY_CHARS = 200


def _show_key(key):
    text = str(key)
    if not text.isprintable():
        text = repr(text)[1:-1]  # escapes line breaks, NUL, ...: still one line
    if len(text) > _KEY_CHARS:
        text = f"{text[:_KEY_CHARS // 2]}...{text[-_KEY_CHARS // 2:]} ({len(text)} characters)"
    return text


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
        super().__init__(f"{_show_key(key)} = {_show_value(value)} is invalid: allowed {allowed}")


def _show_value(value):
    try:
        short = _SHOW.repr(value)
        # nothing was cut: the plain repr is as short and keeps dict order
        return short if "..." in short else repr(value)
    except Exception:  # a value whose repr fails still gets a one-line message
        return f"<{type(value).__name__}>"
