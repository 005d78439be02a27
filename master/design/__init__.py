"""The physical design: one set of quantities, the bindings that carry them to units, default systems."""
from vrtcosim.design.core import *  # noqa: F401,F403
from vrtcosim.design.core import __all__  # noqa: F401
