"""Run ``fmpy simulate`` on each FMU many times, each in a fresh process: no run may crash.

    python benchmarks/stress_fmpy.py --runs 20 [--fmu-dir build/fmus]

Each FMU is simulated with its DefaultExperiment (the thruster also with the
example input file).  Prints a table of exit codes; exits non-zero if any run
did not exit 0 (a crash at process exit shows up as a negative code / 134 / 139).
"""
from __future__ import annotations

import argparse
import collections
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NAMES = ("Thruster", "Vehicle", "Controller", "Ocean")
# the real `fmpy` console script when installed, else the same entry point through this Python
FMPY = [shutil.which("fmpy")] if shutil.which("fmpy") else [
    sys.executable, "-c", "import sys; from fmpy.cli import main; sys.argv[0] = 'fmpy'; sys.exit(main())"]


def cases(fmu_dir: Path):
    for name in NAMES:
        fmu = fmu_dir / f"{name}.fmu"
        yield name, [str(fmu)]
        if name == "Thruster" and (ROOT / "examples" / "thruster_input.csv").exists():
            yield f"{name}+input", [str(fmu), "--input-file", str(ROOT / "examples" / "thruster_input.csv")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--fmu-dir", type=Path, default=None, help="prebuilt FMUs (default: build them into a temp dir)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as td:
        fmu_dir = args.fmu_dir
        if fmu_dir is None:
            from vrtcosim.fmu_build.build import build_all

            fmu_dir = Path(td) / "fmus"
            build_all(fmu_dir, log=lambda *_: None)
        missing = [n for n in NAMES if not (fmu_dir / f"{n}.fmu").exists()]
        if missing:
            print(f"stress_fmpy: error: missing FMUs in {fmu_dir}: {', '.join(missing)}", file=sys.stderr)
            return 2
        codes = collections.defaultdict(collections.Counter)
        t0 = time.perf_counter()
        for name, cmd in cases(fmu_dir):
            for _ in range(args.runs):
                out = Path(td) / "out.csv"
                p = subprocess.run([*FMPY, "simulate", *cmd, "--output-file", str(out)],
                                   capture_output=True, text=True, timeout=300)
                codes[name][p.returncode] += 1
                if p.returncode != 0:
                    tail = (p.stderr or p.stdout).strip().splitlines()[-3:]
                    print(f"  {name}: exit {p.returncode}: {' | '.join(tail)}")
        bad = 0
        print(f"{'case':18s} {'runs':>5s}  exit codes")
        for name, c in codes.items():
            print(f"{name:18s} {sum(c.values()):5d}  {dict(c)}")
            bad += sum(n for code, n in c.items() if code != 0)
        print(f"{bad} of {sum(sum(c.values()) for c in codes.values())} runs failed "
              f"({time.perf_counter() - t0:.1f} s)")
        return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
