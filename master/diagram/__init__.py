"""Block diagrams of a system: units as blocks with their inputs and outputs, connections as arrows.

:func:`build_diagram` turns a :class:`~vrtcosim.system.System` into a :class:`Diagram` (plain data:
the graph that is drawn, so that tests check nodes and edges, not pixels); :func:`draw` draws it with
matplotlib (PNG or SVG by the file's suffix).  Connections that sum into one input
(``combine="sum"``: N thruster pairs into ``vehicle.thrust``) meet in a sum node; a unit swapped for
hardware (kind ``hardware``) is marked; each block carries its place in the algorithm's order (Gauss-
Seidel: the stepping sequence; Jacobi: every unit steps from the inputs at t, one phase, all 1).
The layout is layered by that order: a unit sits one column right of the units it takes inputs from
earlier in the order; feedback connections (against the order) run below the blocks.
"""
from vrtcosim.diagram.draw import draw, layout
from vrtcosim.diagram.graph import FORMATS, Block, Diagram, DiagramError, Edge, SumNode, build_diagram

__all__ = ["Block", "SumNode", "Edge", "Diagram", "DiagramError", "build_diagram", "layout", "draw", "FORMATS"]
