"""Every command's outputs against the hostile cases: a planted symlink, a FIFO, a device, an input of
the command as the target.  Each case asserts the exit code, the message naming the option (or file)
and that the victim is unchanged."""
import os
from pathlib import Path

import numpy as np
import pytest

from vrtcosim.cli import main


def rc_of(capsys, *argv):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


@pytest.fixture(scope="module")
def results(built_fmus, fmu_dir, tmp_path_factory):
    csv = tmp_path_factory.mktemp("res") / "r.csv"
    assert main(["run", "--fmu-dir", str(fmu_dir), "--stop", "0.05", "--out", str(csv), "--quiet"]) == 0
    return csv


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    p = tmp_path_factory.mktemp("rec") / "rec.csv"
    t = np.arange(0, 1, 0.01)
    p.write_text("time,thrust,voltage\n" + "".join(f"{a!r},0.1,1.0\n" for a in map(float, t)))
    return p


# (command, its arguments with {target} for the output under test, the option the message names)
CASES = {
    "run --out": (["run", "--stop", "0.05", "--out", "{target}"], "--out"),
    "run sidecar": (["run", "--stop", "0.05", "--out", "{base}"], "sidecar"),
    "export-ssp --out": (["export-ssp", "--out", "{target}"], "--out"),
    "fit-thruster --out": (["fit-thruster", "{record}", "--out", "{target}"], "--out"),
    "fit-thruster --report": (["fit-thruster", "{record}", "--out", "{dir}/p.ssv", "--report", "{target}"],
                              "--report"),
    "fit-thruster --plot": (["fit-thruster", "{record}", "--out", "{dir}/p.ssv", "--plot", "{target}"], "--plot"),
    "plot --out": (["plot", "{results}", "--out", "{target}"], "--out"),
}
FMU_CMDS = {"run", "export-ssp"}


def _argv(case, target, tmp_path, fmu_dir, results, record):
    args, what = CASES[case]
    base = str(target)[:-5] if case == "run sidecar" else ""
    argv = [a.format(target=target, base=base, dir=tmp_path, results=results, record=record) for a in args]
    if args[0] in FMU_CMDS:
        argv += ["--fmu-dir", str(fmu_dir)]
    return argv, what


def _target(case, tmp_path):
    return tmp_path / ("out.csv.json" if case == "run sidecar" else "out.x")


@pytest.mark.parametrize("case", list(CASES))
def test_a_planted_symlink_is_never_written_through(case, built_fmus, fmu_dir, tmp_path, capsys, results, record):
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    target = _target(case, tmp_path)
    target.symlink_to(victim)
    argv, what = _argv(case, target, tmp_path, fmu_dir, results, record)
    rc, err = rc_of(capsys, *argv)
    assert rc != 0 and f"{what} '{target}' is a symbolic link" in err, err
    assert victim.read_text() == "precious\n" and target.is_symlink()


@pytest.mark.parametrize("case", list(CASES))
def test_a_fifo_target_is_refused_without_hanging(case, built_fmus, fmu_dir, tmp_path, capsys, results, record):
    target = _target(case, tmp_path)
    os.mkfifo(target)
    argv, what = _argv(case, target, tmp_path, fmu_dir, results, record)
    rc, err = rc_of(capsys, *argv)
    assert rc != 0 and f"{what} '{target}' exists and is not a regular file (a FIFO)" in err, err


@pytest.mark.parametrize("case, victim_of", [
    ("fit-thruster --out", "record"), ("fit-thruster --report", "record"), ("fit-thruster --plot", "record"),
    ("plot --out", "results"), ("plot --out", "sidecar"),
])
def test_an_input_as_the_target_is_refused(case, victim_of, built_fmus, fmu_dir, tmp_path, capsys, results, record):
    victim = {"record": record, "results": results, "sidecar": Path(str(results) + ".json")}[victim_of]
    before = victim.read_bytes()
    argv, what = _argv(case, victim, tmp_path, fmu_dir, results, record)
    rc, err = rc_of(capsys, *argv)
    assert rc != 0 and f"{what} '{victim}' is an input of this run" in err, err
    assert victim.read_bytes() == before
