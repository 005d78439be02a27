"""SSP 1.0: read and write system structure (.ssd), parameter values (.ssv), import and export."""
from vrtcosim.ssp.core import *  # noqa: F401,F403
