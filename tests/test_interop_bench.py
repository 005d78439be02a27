"""benchmarks/peers.py stays runnable: a very short run of every available tool, pinned, one run each."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from vrtcosim.interop import peers

pytestmark = pytest.mark.interop

ROOT = Path(__file__).resolve().parent.parent


def test_peers_benchmark_smoke(built_fmus, fmu_dir):
    tools = ["vrtcosim", "fmpy-ssp", "fmpy-loop"]
    for t in ("libcosim", "ecos"):
        ok, why = peers.available(t)
        if ok:
            tools.append(t)
        else:
            print(why)
    cmd = [sys.executable, str(ROOT / "benchmarks" / "peers.py"), "--duration", "0.1", "--runs", "1",
           "--modes", "pinned", "--fmu-dir", str(fmu_dir), "--tools", ",".join(tools)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = {}
    for line in p.stdout.splitlines():
        m = re.match(r"^pinned\s+(\S+)\s+(\d+)\s+([\d.]+)\s+(\d+)\s+([\d.]+)$", line)
        if m:
            rows[m.group(1)] = (float(m.group(2)), float(m.group(3)))
    assert set(rows) == set(tools), p.stdout
    assert rows["vrtcosim"][1] == 1.0  # our ratio to ourselves
    for tool, (rate, ratio) in rows.items():
        assert rate > 0 and ratio > 0, (tool, rate, ratio)
