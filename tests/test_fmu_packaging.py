"""Each FMU is packaged as the Reference-FMUs are: licence entry point, reference output, deflated members.

* ``documentation/licenses/license.txt`` (the entry point FMI 2.0.3 section 2.3 names) lists the two
  licence files, which index.html links;
* ``extra/org.fmi-standard.fmi-ls-ref/``: the FMI-LS-REF manifest and ``<Model>_out.csv``, the default
  experiment's output computed at build time by running the FMU; a fresh simulation matches it
  within the reference-trajectory tolerance (1e-12 of each channel's largest magnitude,
  tests/test_fmu_reference.py), room for another CPU's rounding;
* every archive member deflated; ``fmpy validate`` reports nothing.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from vrtcosim.fmu_build import reference
from vrtcosim.units.models import MODELS

UNITS = ("thruster", "vehicle", "controller", "ocean")
LIC = "documentation/licenses/"


@pytest.mark.parametrize("unit", UNITS)
def test_fmu_is_packaged_like_the_reference_fmus(unit, built_fmus):
    fmu = built_fmus[unit]
    model_id = MODELS[unit]
    with zipfile.ZipFile(fmu) as z:
        infos = z.infolist()
        names = {i.filename for i in infos}
        print(f"{fmu.name}: " + ", ".join(sorted(names)))
        # licences: the entry point names both files, no two names differing only in case
        assert {LIC + "license.txt", LIC + "vrtcosim-MIT.txt", LIC + "pythonfmu-LICENSE.txt"} <= names
        assert len({n.lower() for n in names}) == len(names)
        entry = z.read(LIC + "license.txt").decode()
        assert "vrtcosim-MIT.txt" in entry and "pythonfmu-LICENSE.txt" in entry
        assert "MIT License" in z.read(LIC + "vrtcosim-MIT.txt").decode()
        page = z.read("documentation/index.html").decode()
        for target in ("licenses/license.txt", "licenses/vrtcosim-MIT.txt", "licenses/pythonfmu-LICENSE.txt",
                       "../" + reference.MANIFEST, "../" + reference.result_name(model_id)):
            assert f'href="{target}"' in page, target
        # FMI-LS-REF: the manifest names the result file, which is there
        root = ET.fromstring(z.read(reference.MANIFEST))
        ns = "{http://fmi-standard.org/fmi-ls-manifest}"
        assert root.tag == "fmiReferences" and root.get(ns + "fmi-ls-name") == "org.fmi-standard.fmi-ls-ref"
        (rel,) = root.findall("Related")
        assert rel.get("role") == "result" and rel.get("type") == "text/csv"
        assert f"{reference.LS_REF_DIR}/{rel.get('source')}" == reference.result_name(model_id) in names
        # every member compressed
        stored = [i.filename for i in infos if i.compress_type != zipfile.ZIP_DEFLATED]
        assert stored == [], stored
    assert validate_fmu(str(fmu)) == []


@pytest.mark.parametrize("unit", UNITS)
def test_reference_output_matches_a_fresh_simulation(unit, built_fmus):
    fmu = built_fmus[unit]
    model_id = MODELS[unit]
    with zipfile.ZipFile(fmu) as z:
        names, ref = reference.read_csv(z.read(reference.result_name(model_id)).decode())
    fresh_names, rows = reference.simulate_default(fmu)
    got = np.array(rows, dtype=float)
    assert names == fresh_names and names[0] == "time" and len(names) > 2
    assert got.shape == ref.shape
    de = read_model_description(str(fmu)).defaultExperiment
    n = int(round((float(de.stopTime) - float(de.startTime)) / float(de.stepSize)))
    assert ref.shape[0] == n + 1  # t0 and every step of the default experiment
    assert np.array_equal(got[:, 0], ref[:, 0])
    scale = np.max(np.abs(ref[:, 1:]), axis=0)
    err = np.max(np.abs(got[:, 1:] - ref[:, 1:]), axis=0)
    bad = {c: (float(e), float(s)) for c, e, s in zip(names[1:], err, scale) if e > 1e-12 * s}
    assert not bad, f"outputs off the FMU's own reference (max |dy|, max |y_ref|): {bad}"
    if unit == "controller":  # holding station at 0 with the position at 0: a PD at rest outputs zeros
        assert np.all(scale == 0), dict(zip(names[1:], scale))
    else:
        assert np.any(scale > 0), "the default experiment produced nothing but zeros"
