"""The one runner of the model protocol (glue.ModelProtocol), shared by the FMU glue and the
master's physics units, so that a physics unit equals its FMU bit for bit by construction.

It holds the inputs (a dict the model reads), the outputs (a list in the unit's output order),
the lazy direct-feedthrough flag and the first non-finite Real input; it calls the model and
checks its outputs.  Errors are raised; each caller words and reports them its own way.
A model whose ``NUMPY_FREE`` is true is called as is, others inside
``numpy.errstate(all="ignore")`` (numpy warnings must not reach the host's stderr).
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy


class ModelRunner:
    """Run one model: ``inputs`` (name -> value), ``values`` (outputs, in ``out_names`` order)."""

    __slots__ = ("in_names", "in_real", "out_names", "out_real", "feedthrough", "inputs", "values",
                 "model", "dirty", "bad", "_list", "_perm", "_quiet")

    def __init__(self, inputs: Sequence[Tuple[str, str, Any]], outputs: Sequence[Tuple[str, str]],
                 feedthrough: bool):
        """``inputs``: (name, type, start); ``outputs``: (name, type); ``feedthrough``: any output
        depends directly on an input."""
        self.in_names = [n for n, _, _ in inputs]
        self.in_real = [n for n, t, _ in inputs if t == "Real"]
        self.out_names = [n for n, _ in outputs]
        self.out_real = [i for i, (_, t) in enumerate(outputs) if t == "Real"]
        self.feedthrough = bool(feedthrough)
        self.inputs: Dict[str, Any] = {n: s for n, _, s in inputs}
        self.values: List[Any] = [0.0] * len(self.out_names)
        self.model = None
        self.dirty = False
        self.bad: Optional[str] = None
        self._list = None
        self._perm = None
        self._quiet = None
        self.bad = self.find_bad()

    # ----------------------------------------------------------------- inputs
    def find_bad(self) -> Optional[str]:
        """The first Real input that is not a finite number, worded for the user; None if all are."""
        inp = self.inputs
        for n in self.in_real:
            x = inp[n]
            try:
                ok = math.isfinite(float(x))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                return f"input '{n}' is {x!r} (must be a finite number)"
        return None

    def set_input(self, name: str, value) -> None:
        self.inputs[name] = value
        self.dirty = True
        self.bad = self.find_bad()

    def set_reals(self, names: Sequence[str], values: Sequence[float]) -> None:
        """Set Real inputs (floats): the hot path, a finiteness check only when needed."""
        inp = self.inputs
        odd = False
        for n, v in zip(names, values):
            inp[n] = v
            if v - v != 0.0:  # NaN or +-inf
                odd = True
        self.dirty = True
        if odd or self.bad is not None:
            self.bad = self.find_bad()

    # ------------------------------------------------------------------ model
    def attach(self, model) -> None:
        """Use ``model`` (built and validated by the caller) and pick its fastest output path."""
        self.model = model
        self._quiet = None if getattr(model, "NUMPY_FREE", False) else _errstate
        self._list = self._perm = None
        names = getattr(model, "OUTPUTS", None)
        fn = getattr(model, "output_list", None)
        if names is not None and fn is not None and set(self.out_names) <= set(names):
            self._list = fn
            names = list(names)
            if names != self.out_names:
                self._perm = [names.index(n) for n in self.out_names]

    def initialize(self, t0: float) -> None:
        q = self._quiet
        if q is None:
            self.model.initialize(t0, self.inputs)
        else:
            with q():
                self.model.initialize(t0, self.inputs)

    def advance(self, t: float, h: float) -> None:
        """model.step(t, h, inputs) (inputs held over the step)."""
        q = self._quiet
        if q is None:
            self.model.step(t, h, self.inputs)
        else:
            with q():
                self.model.step(t, h, self.inputs)

    def publish(self) -> None:
        """Evaluate the outputs at the current state and inputs into ``values`` and check them.

        Raises KeyError(name) for an output the model did not return and FloatingPointError for a
        non-finite Real output (the values are then left as they were).
        """
        q = self._quiet
        if q is None:
            vals = self._evaluate()
        else:
            with q():
                vals = self._evaluate()
        try:
            s = sum(vals)
            ok = s - s == 0.0
        except TypeError:
            ok = False
        if not ok:
            for i in self.out_real:
                x = vals[i]
                try:
                    fine = math.isfinite(float(x))
                except (TypeError, ValueError):
                    fine = False
                if not fine:
                    raise FloatingPointError(f"output '{self.out_names[i]}' became {x}")
        self.values = vals
        self.dirty = False

    def _evaluate(self) -> list:
        fn = self._list
        if fn is not None:
            vals = fn(self.inputs)
            perm = self._perm
            return vals if perm is None else [vals[j] for j in perm]
        d = self.model.outputs(self.inputs)
        return [d[n] for n in self.out_names]

    def step(self, t: float, h: float) -> None:
        self.advance(t, h)
        self.publish()

    def refresh(self) -> None:
        """Re-evaluate direct-feedthrough outputs after an input changed (not with a bad input)."""
        if self.dirty and self.feedthrough and self.model is not None and self.bad is None:
            self.publish()


def _errstate():
    return numpy.errstate(all="ignore")


__all__ = ["ModelRunner"]
