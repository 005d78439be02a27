"""Drawing a :class:`~vrtcosim.diagram.graph.Diagram` with matplotlib: the layout of its columns, PNG/SVG."""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional, Tuple

from vrtcosim.diagram.graph import FORMATS, Diagram, DiagramError
from vrtcosim.files import replace_at_end

_LINE = 0.32  # height of one port row
_W = 3.2  # block width
_GAP_X = 2.6  # between columns
_GAP_Y = 0.7  # between blocks of one column


def _columns(d: Diagram) -> Dict[str, int]:
    """Column of each block: one right of the furthest block it takes inputs from earlier in the order."""
    rank = {u: i for i, u in enumerate(d.order)}
    preds: Dict[str, set] = {u: set() for u in d.blocks}
    sum_srcs: Dict[str, set] = {}
    for e in d.edges:
        if e.dst[0] in d.sums:
            sum_srcs.setdefault(e.dst[0], set()).add(e.src[0])
    for e in d.edges:
        srcs = sum_srcs.get(e.src[0], {e.src[0]})
        for s in srcs:
            if e.dst[0] in d.blocks and s in d.blocks and rank[s] < rank[e.dst[0]]:
                preds[e.dst[0]].add(s)
    col: Dict[str, int] = {}
    for u in sorted(d.blocks, key=rank.get):
        col[u] = 1 + max((col[p] for p in preds[u] if p in col), default=-1)
    return col


def layout(d: Diagram) -> Dict[str, Tuple[float, float, float, float]]:
    """(x, y, width, height) of every block and sum node (data units; y grows upwards)."""
    col = _columns(d)
    rank = {u: i for i, u in enumerate(d.order)}
    boxes: Dict[str, Tuple[float, float, float, float]] = {}
    by_col: Dict[int, List[str]] = {}
    for u in sorted(d.blocks, key=rank.get):
        by_col.setdefault(col[u], []).append(u)
    for c, units in by_col.items():
        y = 0.0
        for u in units:
            b = d.blocks[u]
            h = _LINE * (max(len(b.inputs), len(b.outputs), 1) + 1.6)
            boxes[u] = (c * (_W + _GAP_X), y - h, _W, h)
            y -= h + _GAP_Y
    for key, s in d.sums.items():
        x, y, w, h = boxes[s.dst[0]]
        py = _port_y(d, boxes, s.dst[0], s.dst[1], "in")
        boxes[key] = (x - 0.9, py - 0.2, 0.4, 0.4)
    return boxes


def _port_y(d: Diagram, boxes, unit: str, port: str, side: str) -> float:
    b = d.blocks[unit]
    x, y, w, h = boxes[unit]
    names = b.inputs if side == "in" else b.outputs
    i = names.index(port) if port in names else 0
    return y + h - _LINE * (1.3 + i) - _LINE / 2


def draw(d: Diagram, path, caption: Optional[str] = None) -> Dict[str, List]:
    """Draw ``d`` into ``path`` (.png or .svg); returns what was drawn: {"blocks": [...], "sums": [...],
    "edges": [(src, dst), ...]} with the names of :class:`Diagram` (the tests compare them)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # no pyplot: the caller's backend is untouched
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, FancyArrowPatch, FancyBboxPatch
    from matplotlib.path import Path as MplPath

    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise DiagramError(f"--out {str(path)!r}: give a .png or .svg file name")
    boxes = layout(d)

    def anchor(node, port, side):
        if node in d.sums:
            x, y, w, h = boxes[node]
            return (x + w, y + h / 2) if side == "out" else (x, y + h / 2)
        x, y, w, h = boxes[node]
        return (x + w, _port_y(d, boxes, node, port, "out")) if side == "out" else (x, _port_y(d, boxes, node,
                                                                                                   port, "in"))

    ends = [(e, anchor(e.src[0], e.src[1], "out"), anchor(e.dst[0], e.dst[1], "in")) for e in d.edges]
    n_back = sum(1 for _, a, b in ends if not b[0] > a[0] + 0.3)
    xs = [b[0] for b in boxes.values()] + [b[0] + b[2] for b in boxes.values()]
    ys = [b[1] for b in boxes.values()] + [b[1] + b[3] for b in boxes.values()]
    x0, x1, y0, y1 = min(xs) - 2.2, max(xs) + 2.2, min(ys) - 1.2 - 0.35 * n_back, max(ys) + 0.9
    scale = 0.55
    fig = Figure(figsize=(max(6.0, (x1 - x0) * scale), max(3.0, (y1 - y0) * scale + (0.6 if caption else 0))))
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0.08 if caption else 0, 1, 0.92 if caption else 1])
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.axis("off")
    drawn: Dict[str, List] = {"blocks": [], "sums": [], "edges": []}
    for u, b in d.blocks.items():
        x, y, w, h = boxes[u]
        fc, ec = ("#fde3d8", "#b03a1a") if b.swapped else ("#dde8f5", "#2b4c7e")
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.05", fc=fc, ec=ec, lw=1.4))
        if b.swapped:  # a light hatch (its colour is the patch's edge colour) under the labels
            ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.05", fc="none", ec="#f2b9a6", lw=0,
                                        hatch="//"))
        title = u if not b.model or b.model == u else f"{u} ({b.model})"
        ax.text(x + w / 2, y + h - _LINE * 0.6, title, ha="center", va="center", fontsize=9, weight="bold")
        if b.swapped:
            ax.text(x + w / 2, y - 0.25, f"hardware: {b.source}", ha="center", va="top", fontsize=6.5, color=ec)
        ax.add_patch(Circle((x, y + h), 0.28, fc="white", ec=ec, lw=1.2, zorder=5))
        ax.text(x, y + h, str(b.order), ha="center", va="center", fontsize=8, weight="bold", zorder=6)
        for side, names in (("in", b.inputs), ("out", b.outputs)):
            for p in names:
                py = _port_y(d, boxes, u, p, side)
                if side == "in":
                    ax.text(x + 0.1, py, p, ha="left", va="center", fontsize=6)
                else:
                    ax.text(x + w - 0.1, py, p, ha="right", va="center", fontsize=6)
        drawn["blocks"].append(u)
    for key in d.sums:
        x, y, w, h = boxes[key]
        ax.add_patch(Circle((x + w / 2, y + h / 2), w / 2, fc="white", ec="black", lw=1.2))
        ax.text(x + w / 2, y + h / 2, "\u03a3", ha="center", va="center", fontsize=9)
        drawn["sums"].append(key)

    floor = min(b[1] for b in boxes.values()) - 0.5  # feedback lanes run below every block
    lane = 0
    for e, a, b in ends:
        if b[0] > a[0] + 0.3:  # forward: a straight arrow
            patch = FancyArrowPatch(a, b, arrowstyle="-|>", mutation_scale=9, lw=0.9, color="#333333", zorder=3)
        else:  # feedback: out to the right, down to its own lane, back left, up into the input
            y = floor - 0.35 * lane
            lane += 1
            xa, xb = a[0] + 0.3 + 0.15 * lane, b[0] - 0.3 - 0.15 * lane
            verts = [a, (xa, a[1]), (xa, y), (xb, y), (xb, b[1]), b]
            patch = FancyArrowPatch(path=MplPath(verts), arrowstyle="-|>", mutation_scale=9, lw=0.9,
                                    color="#7a1f1f", zorder=3)
        ax.add_patch(patch)
        drawn["edges"].append((e.src, e.dst))
    what = ("Gauss-Seidel: numbered in stepping order" if d.algorithm == "gauss-seidel" else
            "Jacobi: every unit steps from the inputs at t (one phase)" if d.algorithm == "jacobi" else
            f"{d.algorithm}: numbered in its order")
    ax.text(x0 + 0.2, y1 - 0.3, f"{d.system}  -  {what}; feedback arrows run below; \u03a3 = summing connection",
            ha="left", va="top", fontsize=7, color="#444444")
    if caption:
        fig.text(0.5, 0.03, caption, ha="center", va="center", fontsize=8, wrap=True)
    with replace_at_end(path, "wb", what="--out") as f:  # never through a link planted meanwhile, whole or not at all
        fig.savefig(f, format=fmt, dpi=120)
    return drawn


__all__ = ["layout", "draw"]
