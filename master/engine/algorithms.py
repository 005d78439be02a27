"""Co-simulation algorithms: the order units step in and the loop that steps them.

An :class:`Algorithm` has two methods (as libcosim's ``algorithm`` and ecos's interface):
:meth:`Algorithm.order` (the stepping order of the units, from the connection graph) and
:meth:`Algorithm.loop` (a ``run_steps(k0, k1)`` over a prepared step plan).  Multi-rate
schedules (:class:`~vrtcosim.engine.plan.Rate`) belong to the plan, so every algorithm takes
them.  A new algorithm is one class with ``@register``; the CLI and SSP import list
:data:`ALGORITHMS`.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Dict, Iterable, List, Sequence, Tuple, Type

from vrtcosim.engine import loops
from vrtcosim.engine.graph import dependency_order
from vrtcosim.engine.plan import StepPlan

#: name -> algorithm class, in registration order (the first is the default)
ALGORITHMS: Dict[str, Type["Algorithm"]] = {}


def register(cls: Type["Algorithm"]) -> Type["Algorithm"]:
    ALGORITHMS[cls.name] = cls
    return cls


class Algorithm(ABC):
    """How a fixed-step master steps its units."""

    name: str = ""
    #: whether results depend on the stepping order (the CLI says so in its help)
    order_matters: bool = True

    @abstractmethod
    def order(self, names: Sequence[str], edges: Iterable[Tuple[str, str]]) -> List[str]:
        """The stepping order of the units ``names`` (declaration order) given unit-level ``edges``."""

    @abstractmethod
    def loop(self, plan: StepPlan) -> loops.RunSteps:
        """The stepping loop over ``plan`` (``plan.steps`` already in :meth:`order`)."""


@register
class GaussSeidel(Algorithm):
    """Sequential: each unit samples its inputs just before it steps, in dependency order."""

    name = "gauss-seidel"

    def order(self, names, edges):
        return dependency_order(list(names), list(edges))

    def loop(self, plan):
        return loops.gauss_seidel_fast(plan) if plan.simple else loops.gauss_seidel_general(plan)


@register
class Jacobi(Algorithm):
    """Parallel: all inputs sampled at ``t``, then every unit steps; results independent of the order."""

    name = "jacobi"
    order_matters = False

    def order(self, names, edges):
        return sorted(names)  # any order gives the same results; sorted = independent of addition

    def loop(self, plan):
        return loops.jacobi_fast(plan) if plan.simple else loops.jacobi_general(plan)


DEFAULT_ALGORITHM = next(iter(ALGORITHMS))


def algorithm(name: str) -> Algorithm:
    """The algorithm registered as ``name`` (``KeyError`` if there is none)."""
    return ALGORITHMS[name]()
