from .sections import *  # noqa: F401,F403
from .sections import __all__  # noqa: F401
