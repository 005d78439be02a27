"""What :func:`vrtcosim.simulate` returns."""
from __future__ import annotations

from typing import List

import numpy as np


class Result(np.ndarray):
    """A run's recorded rows: a numpy structured array, ``time`` [s] first, then one ``unit.variable``
    column per recorded variable (the layout of fmpy's ``simulate_fmu``).

    It is a plain ``numpy.ndarray`` in every respect (``res["time"]``, slicing, ``np.savetxt``);
    ``variables`` lists the recorded columns.
    """

    @property
    def variables(self) -> List[str]:
        names = self.dtype.names or ()
        return [n for n in names if n != "time"]
