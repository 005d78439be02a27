"""A sixth experiment, registered from outside the product the way docs/architecture.md says.

``VRTCOSIM_EXPERIMENTS=toy_experiment`` with this folder on ``PYTHONPATH`` registers it.  Its tasks
square numbers in sweep workers (no FMU), its summary sums them, writes a table and a figure.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List

from vrtcosim.experiments.common import pyplot, save_figure
from vrtcosim.experiments.registry import Experiment
from vrtcosim.experiments.sweep import Task
from vrtcosim.files import write_text


@dataclass(frozen=True)
class ToySettings:
    n: int = 4  # numbers squared: 1 .. n
    scale: float = 0.5  # each square times this

    def validate(self) -> "ToySettings":
        if int(self.n) != self.n or self.n < 1:
            raise ValueError(f"toy 'n' = {self.n!r} must be a whole number >= 1")
        return self


def square(params: Dict[str, Any], fmu_dir=None) -> Dict[str, Any]:
    """One task: x^2 scale, and the process it ran in."""
    import os

    x = float(params["x"])
    return {"x": x, "value": x * x * float(params["scale"]), "pid": os.getpid()}


class Toy(Experiment):
    name = "toy"
    title = "squares in sweep workers (a test of the experiment contract)"
    Settings = ToySettings
    QUICK = {"n": 3}
    FIGURES = ("toy.png",)
    REQUIRED = ("toy.sum",)

    def tasks(self, settings) -> Dict[str, List[Task]]:
        return {"toy": [Task("toy_experiment:square", {"x": i, "scale": settings.scale}, cost=1.0, key=f"toy-{i}")
                        for i in range(1, settings.n + 1)]}

    def summarize(self, rows, settings, out: Path, failures) -> Dict[str, Any]:
        r = [x for x in rows["toy"] if x is not None]
        write_text(Path(out) / "toy.csv", "x,value\n" + "".join(f"{x['x']!r},{x['value']!r}\n" for x in r))
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(3, 2))
        ax.plot([x["x"] for x in r], [x["value"] for x in r], "o-")
        fig_path = save_figure(fig, Path(out) / "toy.png")
        return {"toy": {"values": [x["value"] for x in r], "sum": sum(x["value"] for x in r),
                        "pids": sorted({x["pid"] for x in r}), "failed": len(failures.get("toy", [])),
                        "settings": {"n": settings.n, "scale": settings.scale},
                        "files": [str(Path(out) / "toy.csv"), str(fig_path)]}}

    def headline(self, summary) -> List[str]:
        t = summary.get("toy")
        return [f"toy: sum of {len(t['values'])} scaled squares = {t['sum']:g}"] if t else []


VRTCOSIM_EXPERIMENTS = [Toy]
