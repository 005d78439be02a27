"""The default system's block diagram for ``vrtcosim reproduce`` (``system_diagram.png``)."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Dict

from vrtcosim.design import default_system
from vrtcosim.diagram import build_diagram, draw

CAPTION = ("The default system as co-simulated: the ocean's current into the vehicle, the controller's voltage into "
           "the thruster, its thrust into the vehicle (and the observer), the vehicle's position back into the "
           "controller. The paper draws the same loop as block diagrams: Fig. 10 (the hybrid simulation), Fig. 13 "
           "(the feedback loop), Fig. 15 (the vehicle-feedback control with the fluid-velocity observer).")


def write_default_diagram(out, fmu_dir) -> Dict[str, Any]:
    """Draw the default system into ``out/system_diagram.png``; what the summary records of it."""
    d = build_diagram(default_system(fmu_dir=str(fmu_dir)))
    path = Path(out) / "system_diagram.png"
    drawn = draw(d, path, caption=CAPTION)
    return {"file": str(path), "units": drawn["blocks"], "arrows": len(drawn["edges"]), "algorithm": d.algorithm,
            "order": d.order, "caption": CAPTION}
