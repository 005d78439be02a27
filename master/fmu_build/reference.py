"""The default experiment's reference output inside each FMU, as the Reference-FMUs ship it.

Layout of the FMI-LS-REF draft (``fmi-ls-version`` 1.0.0-alpha.1, modelica/fmi-ls-ref), as the
Reference-FMUs use it: ``extra/org.fmi-standard.fmi-ls-ref/fmi-ls-manifest.xml`` naming one
``Related`` file of role ``result``, ``<Model>_out.csv``: a ``time`` column and one column per
output, a row per step of the default experiment, the FMU's start values and no input file.

The output is computed at build time by running the built FMU itself (fmpy, in a child process so
that the build's interpreter never loads the FMU's modules), and written with ``repr`` (exact).
"""
from __future__ import annotations

import csv
import io
import subprocess
import sys
from pathlib import Path
from typing import List, Sequence, Tuple

import fmpy
import numpy as np

LS_REF_DIR = "extra/org.fmi-standard.fmi-ls-ref"
MANIFEST = f"{LS_REF_DIR}/fmi-ls-manifest.xml"
LS_VERSION = "1.0.0-alpha.1"


def result_name(model_id: str) -> str:
    return f"{LS_REF_DIR}/{model_id}_out.csv"


def manifest(model_id: str) -> str:
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiReferences
    xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xmlns:fmi-ls="http://fmi-standard.org/fmi-ls-manifest"
    fmi-ls:fmi-ls-name="org.fmi-standard.fmi-ls-ref"
    fmi-ls:fmi-ls-version="{LS_VERSION}"
    fmi-ls:fmi-ls-description="Layered Standard providing information on related files included in an FMU.">
    <Related type="text/csv" source="{model_id}_out.csv" role="result" description="Output of the default experiment (start values, no input), computed by running this FMU at build time"/>
</fmiReferences>
"""


def simulate_default(fmu) -> Tuple[List[str], List[Tuple[float, ...]]]:
    """Run ``fmu``'s default experiment in this process: (["time", outputs...], rows)."""
    md = fmpy.read_model_description(str(fmu))
    de = md.defaultExperiment
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    res = fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation", start_time=float(de.startTime),
                            stop_time=float(de.stopTime), step_size=float(de.stepSize),
                            output_interval=float(de.stepSize), output=outputs)
    names = ["time"] + outputs
    return names, [tuple(float(row[n]) for n in names) for row in res]


def to_csv(names: Sequence[str], rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for row in rows:
        w.writerow([repr(float(x)) for x in row])
    return buf.getvalue()


def read_csv(text: str) -> Tuple[List[str], np.ndarray]:
    """(names, array of rows) of a ``_out.csv``."""
    lines = list(csv.reader(io.StringIO(text)))
    return lines[0], np.array([[float(x) for x in r] for r in lines[1:]], dtype=float)


def reference_output(fmu: Path, timeout: float = 600.0) -> str:
    """The default experiment's output of ``fmu`` as CSV text, computed in a child interpreter."""
    p = subprocess.run([sys.executable, "-m", "vrtcosim.fmu_build.reference", str(fmu)], capture_output=True,
                       text=True, timeout=timeout)
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise RuntimeError(f"{Path(fmu).name}: its default experiment failed at build time: {tail}")
    return p.stdout


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    names, rows = simulate_default(args[0])
    sys.stdout.write(to_csv(names, rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
