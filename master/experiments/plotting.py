"""Draw recorded signals to PNG (matplotlib, Agg backend: no display needed)."""
from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from vrtcosim.engine.recording import read_csv, read_sidecar, sidecar_path
from vrtcosim.files import check_output, replace_at_end
from vrtcosim.system import suggest


def select(columns: Sequence[str], wanted: Optional[Sequence[str]]) -> List[str]:
    """Columns to draw: names ``unit.variable`` or whole units (``vehicle``); unknown -> ValueError."""
    cols = [c for c in columns if c != "time"]
    if not wanted:
        return cols
    units = OrderedDict((c.split(".", 1)[0], None) for c in cols)
    out: List[str] = []
    for w in wanted:
        if w in cols:
            sel = [w]
        elif w in units:
            sel = [c for c in cols if c.split(".", 1)[0] == w]
        else:
            raise ValueError(f"no column or unit '{w}' in the results{suggest(w, cols + list(units))}")
        out.extend(c for c in sel if c not in out)
    return out


def plot_results(data: np.ndarray, out, variables: Optional[Sequence[str]] = None,
                 units: Optional[Dict[str, str]] = None, per: str = "unit", title: Optional[str] = None,
                 inputs=()) -> Path:
    """One subplot per unit (or per variable), shared time axis; returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = data.dtype.names or ()
    if "time" not in names:
        raise ValueError("the results have no 'time' column")
    cols = select(names, variables)
    if not cols:
        raise ValueError("nothing to plot (no columns besides time)")
    units = units or {}
    groups: "OrderedDict[str, List[str]]" = OrderedDict()
    for c in cols:
        key = c.split(".", 1)[0] if per == "unit" else c
        groups.setdefault(key, []).append(c)
    n = len(groups)
    fig, axes = plt.subplots(n, 1, figsize=(9, max(2.2 * n, 3.0)), sharex=True, squeeze=False)
    t = data["time"]
    for ax, (key, cs) in zip(axes[:, 0], groups.items()):
        for c in cs:
            u = units.get(c, "")
            label = c.split(".", 1)[1] if per == "unit" and "." in c else c
            ax.plot(t, data[c], label=f"{label} [{u}]" if u else label, lw=1.0)
        if per == "unit":
            ax.set_title(key, fontsize=9, loc="left")
            ulist = sorted({units.get(c, "") for c in cs} - {""})
            if len(ulist) == 1:
                ax.set_ylabel(ulist[0])
            ax.legend(fontsize=7, loc="best", ncol=2 if len(cs) > 4 else 1)
        else:
            u = units.get(key, "")
            ax.set_ylabel(f"{key} [{u}]" if u else key, fontsize=8)
        ax.grid(True, lw=0.3)
    axes[-1, 0].set_xlabel(f"time [{units.get('time', 's') or 's'}]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with replace_at_end(out, "wb", inputs=inputs, what="--out") as f:
            fig.savefig(f, dpi=110, format=out.suffix.lstrip(".").lower() or "png")
    finally:
        plt.close(fig)
    return out


def plot_csv(csv_path, out=None, variables: Optional[Sequence[str]] = None, per: str = "unit",
             title: Optional[str] = None) -> Path:
    """Plot a results CSV; units come from its sidecar JSON when there is one."""
    data = read_csv(csv_path)
    side = read_sidecar(csv_path) or {}
    units = side.get("column_units") or {}
    if title is None and side:
        title = f"{side.get('system', '')} ({side.get('algorithm', '')}, step {side.get('step', '')} s, " \
                f"{side.get('outcome', '')})"
    out = Path(out) if out else Path(csv_path).with_suffix(".png")
    check_output(out, [csv_path, sidecar_path(csv_path)])  # before the work: never the CSV or its sidecar
    return plot_results(data, out, variables, units, per, title, inputs=[csv_path, sidecar_path(csv_path)])
