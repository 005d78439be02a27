"""What each FMU declares about itself (FMI 2.0.3 section 2.3): ``documentation/`` and ``model.png``.

``externalDependencies.txt`` lists exactly what a target needs (the glibc/libstdc++ minimums are
read from the binary); ``index.html`` is generated from the unit's variables, its physics notes and,
if present, ``fmus/<unit>/README.md``; the licences of vrtcosim and of the pythonfmu runtime.
"""
from __future__ import annotations

import ast
import html
import io
import sys
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path
from typing import Dict

from vrtcosim.fmu_build.docs_gen import ORDER, fmt_start
from vrtcosim.fmu_build.reference import LS_VERSION, MANIFEST, result_name
from vrtcosim.units.models import MODELS, model_folder

# Interpreters and numpy versions the C-host tests have run the FMUs with (tests/test_c_hosts.py);
# the numpy floor is the project's own (pyproject.toml).
MEASURED = ("CPython 3.11.2 (Debian 12 libpython3.11 + python3-numpy 1.24.2) and "
            "CPython 3.11.7 in its own prefix (numpy 2.4.6)")

MIT = """MIT License

Copyright (c) vrtcosim developers

Permission is hereby granted, free of charge, to any person obtaining a copy of this software and
associated documentation files (the "Software"), to deal in the Software without restriction,
including without limitation the rights to use, copy, modify, merge, publish, distribute,
sublicense, and/or sell copies of the Software, and to permit persons to whom the Software is
furnished to do so, subject to the following conditions:

The above copyright notice and this permission notice shall be included in all copies or
substantial portions of the Software.

THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR IMPLIED, INCLUDING BUT
NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY, FITNESS FOR A PARTICULAR PURPOSE AND
NONINFRINGEMENT. IN NO EVENT SHALL THE AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES
OR OTHER LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE, ARISING FROM, OUT OF OR IN
CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS IN THE SOFTWARE.
"""


def license_entry(model_id: str) -> str:
    """documentation/licenses/license.txt, the entry point FMI 2.0.3 section 2.3 names."""
    return f"""{model_id}.fmu: licences

This FMU holds code under two licences, both MIT:

- vrtcosim-MIT.txt: the vrtcosim model code (resources/vrtcosim_*), its documentation and
  modelDescription.xml.
- pythonfmu-LICENSE.txt: the PythonFMU runtime (resources/pythonfmu and the binary in
  binaries/linux64/, PythonFMU's export library as vrtcosim's build patches it).
"""


def external_dependencies(model_id: str, libpython: str, reqs: Dict[str, str]) -> str:
    minor = libpython[len("libpython"):].split(".so")[0]
    glibc = reqs.get("GLIBC", "?").replace("GLIBC_", "")
    cxx = reqs.get("GLIBCXX", "?").replace("GLIBCXX_", "")
    return f"""{model_id}.fmu: external dependencies of the Linux x86-64 binary (binaries/linux64/{model_id}.so)

Platform: Linux x86-64 only (no other binary is shipped).
C library: glibc >= {glibc} (highest GLIBC_ symbol version the binary needs).
C++ runtime: libstdc++ with GLIBCXX_{cxx} and {reqs.get('CXXABI', 'CXXABI_?')}, libgcc_s.
Python: CPython {minor} with the shared library {libpython} (the binary embeds CPython through
  pythonfmu and names that library as an optional dependency, DT_AUXILIARY), and numpy >= 1.24
  importable by that interpreter. Measured: {MEASURED}.
The FMU carries its own Python code (resources/); pythonfmu need not be installed.

How to provide them
- Debian/Ubuntu with a Python {minor} system interpreter:
    apt-get install libpython{minor} python3-numpy
  then any C/C++ FMI host loads the FMU with no environment at all.
- A CPython {minor} in its own prefix (pyenv, conda, a custom build with --enable-shared):
    LD_LIBRARY_PATH=<prefix>/lib PYTHONHOME=<prefix> <host> ...
  (numpy installed in that prefix's site-packages; PYTHONPATH may add another folder holding it).
- Python hosts (fmpy, libcosimpy, ecospy): nothing beyond numpy in the host's interpreter; the
  libpython is loaded only if it exists and is then unused.

Failures and what they mean
- The host reports "undefined symbol: _Py_NoneStruct" or a failure to load the binary:
  {libpython} was not found by the dynamic linker (install it or set LD_LIBRARY_PATH).
- "Fatal Python error ... No module named 'encodings'": the interpreter found no standard
  library (set PYTHONHOME=<prefix> of that libpython).
- "{model_id} FMU: cannot import numpy ...": written by the FMU to stderr (whether logging is on
  or not) and, with logging on, logged after PythonFMU's own "Fatal py exception encountered"
  line; it names the interpreter's version and sys.prefix; instantiation fails. Install numpy for
  that interpreter or set PYTHONPATH.
"""


def _notes(unit: str) -> str:
    src = model_folder(unit)
    out = []
    try:
        doc = ast.get_docstring(ast.parse((src / "physics.py").read_text()))
    except (OSError, SyntaxError):
        doc = None
    if doc:
        out.append("<h2>Physics notes (fmus/%s/physics.py)</h2>\n<pre>%s</pre>" % (unit, html.escape(doc)))
    readme = src / "README.md"
    if readme.is_file():
        out.append("<h2>README (fmus/%s/README.md)</h2>\n<pre>%s</pre>" % (unit, html.escape(readme.read_text())))
    return "\n".join(out)


def index_html(unit: str, cls, libpython: str, ext_deps: str) -> str:
    model_id = MODELS[unit]
    ls_ref = result_name(model_id)
    rows = []
    for v in sorted(cls.SPEC, key=lambda v: ORDER.get(v.causality, 9)):
        deps = ", ".join(v.depends) if v.causality == "output" else ""
        cells = [v.name, v.causality, v.type, v.unit if v.type == "Real" else "", fmt_start(v), deps, v.description]
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    start, stop, step = cls.DEFAULT_EXPERIMENT
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{model_id} (vrtcosim)</title></head>
<body>
<h1>{model_id}</h1>
<p>{html.escape(cls.DESCRIPTION)}</p>
<p>FMI 2.0 co-simulation FMU built by vrtcosim with PythonFMU (Krieg &amp; Mohseni, IEEE T-RO 26(3), 2010).
Default experiment: start {start} s, stop {stop} s, step {step} s.</p>
<img src="../model.png" alt="{model_id}: inputs and outputs">
<h2>Variables</h2>
<table border="1" cellspacing="0" cellpadding="3">
<tr><th>variable</th><th>causality</th><th>type</th><th>unit</th><th>start</th><th>depends on</th><th>description</th></tr>
{chr(10).join(rows)}
</table>
<p>'depends on': the inputs an output depends on directly (direct feedthrough).</p>
{_notes(unit)}
<h2>External dependencies</h2>
<pre>{html.escape(ext_deps)}</pre>
<p>Licences (<a href="licenses/license.txt">licenses/license.txt</a>): <a href="licenses/vrtcosim-MIT.txt">vrtcosim
(MIT)</a>, <a href="licenses/pythonfmu-LICENSE.txt">PythonFMU runtime (MIT)</a>.</p>
<p>Reference output of the default experiment (FMI-LS-REF draft {LS_VERSION}):
<a href="../{ls_ref}">{ls_ref}</a>, named by <a href="../{MANIFEST}">{MANIFEST}</a>.</p>
</body></html>
"""


def model_png(cls, model_id: str) -> bytes:
    """A block with the unit's inputs on the left and outputs on the right."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # no pyplot: the caller's backend is untouched
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyBboxPatch

    ins = [v.name for v in cls.SPEC if v.causality == "input"]
    outs = [v.name for v in cls.SPEC if v.causality == "output"]
    n = max(len(ins), len(outs), 1)
    fig = Figure(figsize=(6.4, 0.9 + 0.28 * n), dpi=80)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(0, 12)
    ax.set_ylim(-0.5, n + 0.5)
    ax.axis("off")
    ax.add_patch(FancyBboxPatch((4.2, 0), 3.6, n, boxstyle="round,pad=0.1", fc="#dde8f5", ec="#2b4c7e"))
    ax.text(6, n / 2, model_id, ha="center", va="center", fontsize=12, weight="bold")
    for names, x0, x1, ha, xt in ((ins, 2.8, 4.2, "right", 2.7), (outs, 7.8, 9.2, "left", 9.3)):
        for i, name in enumerate(names):
            y = n - (i + 0.5) * n / len(names)
            ax.annotate("", (x1, y), (x0, y), arrowprops=dict(arrowstyle="->", color="#2b4c7e"))
            ax.text(xt, y, name, ha=ha, va="center", fontsize=7)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _pythonfmu_licence() -> bytes:
    try:
        dist = distribution("pythonfmu")
        for f in dist.files or ():
            if Path(str(f)).name.upper().startswith("LICEN"):
                return Path(dist.locate_file(f)).read_bytes()
    except (PackageNotFoundError, OSError):
        pass
    raise RuntimeError("pythonfmu's licence file was not found in its installed distribution")


def documentation(unit: str, cls, libpython: str, reqs: Dict[str, str], info: dict) -> Dict[str, bytes]:
    """FMU members: documentation/{index.html, externalDependencies.txt, licenses/license.txt and the two licences}, model.png."""
    model_id = MODELS[unit]
    deps = external_dependencies(model_id, libpython, reqs)
    info.update({"requires": reqs, "build_platform": sys.platform})
    return {
        "documentation/externalDependencies.txt": deps.encode(),
        "documentation/index.html": index_html(unit, cls, libpython, deps).encode(),
        "documentation/licenses/license.txt": license_entry(model_id).encode(),
        "documentation/licenses/vrtcosim-MIT.txt": MIT.encode(),
        "documentation/licenses/pythonfmu-LICENSE.txt": _pythonfmu_licence(),
        "model.png": model_png(cls, model_id),
    }
