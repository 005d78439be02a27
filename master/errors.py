"""The base class of every error vrtcosim raises on purpose: ``except vrtcosim.VrtcosimError`` catches them all.

Each error keeps the built-in class it always had as a second base (``DesignError`` is still a
``ValueError``, ``LinkError`` a ``ConnectionError``), so existing ``except`` clauses still match.
"""


class VrtcosimError(Exception):
    """Any error of vrtcosim: bad input (a design, an SSP, a CLI value), a unit or link failing, a build."""
