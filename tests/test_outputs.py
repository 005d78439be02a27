"""Every command's outputs against the hostile cases: a planted symlink (at the target, at a file inside a
folder output, as a subfolder of one), a FIFO at the target, an input of the command as the target, and
two outputs of one command on one path.  Each case asserts the exit code, the one-line message naming the
thing at fault and that the victim is unchanged.

The table below is checked against the CLI itself (``vrtcosim.cli.COMMANDS``, each subcommand's options)
and against the modules of ``master/`` that run as ``python -m``: a new command, a new option naming a
file, or a new module entry point that is not in the table fails ``test_the_table_covers_...``.
"""
import argparse
import ast
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from vrtcosim.cli import COMMANDS, main, make_parser

ROOT = Path(__file__).resolve().parents[1]

# --------------------------------------------------------------------------- the table

#: command -> {option: "file" | "folder"}: every option naming something the command writes
OUTPUT_OPTIONS = {
    "build": {"--out": "folder"},
    "run": {"--out": "file", "--fmu-dir": "folder"},  # and its sidecar <out>.json (case "run sidecar")
    "plot": {"--out": "file"},
    "export-ssp": {"--out": "file", "--fmu-dir": "folder"},
    "design": {"--out": "file"},
    "fit-thruster": {"--out": "file", "--report": "file", "--plot": "file"},
    "transient": {"--out": "folder"},
    "filter-design": {"--out": "folder"},
    "freqresp": {"--out": "folder", "--fmu-dir": "folder"},
    "disturbance": {"--out": "folder", "--fmu-dir": "folder"},
    "reproduce": {"--out": "folder", "--fmu-dir": "folder"},
    "explore": {"--out": "folder", "--resume": "folder", "--summarize": "folder", "--fmu-dir": "folder"},
    "diagram": {"--out": "file"},
}
#: command -> why it writes no file
WRITES_NOTHING = {
    "rig": "serves the rig emulator: a log on stderr, nothing on disk",
    "rig-ping": "prints round trips on stdout",
}
#: options that look like paths (see ``_path_like``) but name what a command reads, or are no paths
NOT_OUTPUTS = {
    "run": {"system", "--params", "--record"},
    "plot": {"csv"},
    "export-ssp": {"--params", "--output"},
    "design": {"--params", "--system"},
    "fit-thruster": {"csv"},
    "explore": {"--designs"},
    "transient": {"--fmu-dir"},  # read only: an absent Thruster.fmu is built into a temporary folder
    "diagram": {"system", "--fmu-dir"},  # --fmu-dir: a name the default system records, not read
    "rig": {"--key-file"},
    "rig-ping": {"--key-file", "--outputs"},
}
#: modules of master/ with a ``python -m`` entry point -> {option: kind} they write, or why nothing
MODULE_MAINS = {
    "vrtcosim.experiments.claims": {"--out": "folder", "--docs": "file"},
    "vrtcosim.fmu_build.pythonfmu_patch": {"FMU": "file"},  # patches the FMUs named, in place
    "vrtcosim.fmu_build.docs_gen": "prints the generated variable tables on stdout",
    "vrtcosim.fmu_build.reference": "prints an FMU's reference CSV on stdout",
    "vrtcosim.__main__": "the vrtcosim command (the table above)",
    "vrtcosim.cli.__main__": "the vrtcosim command (the table above)",
}

#: words of an option's name (split at '-', '_') that say it names a file or a folder
PATH_WORDS = {"out", "output", "file", "dir", "folder", "path", "report", "plot", "docs", "resume", "summarize",
              "log", "save", "dump", "csv", "system", "params", "designs", "key", "dest", "to", "into"}


def _path_like(action) -> bool:
    if isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction, argparse._StoreConstAction,
                           argparse._CountAction, argparse._VersionAction)):
        return False
    words = {w.lower() for n in list(action.option_strings) + [action.dest] for w in re.split(r"[-_]+", n) if w}
    return (action.type is Path or bool(words & PATH_WORDS)
            or bool(re.search(r"FILE|DIR|SSP|CSV|PATH", str(action.metavar or ""))))


def _subparsers():
    p = make_parser()
    return next(a for a in p._actions if isinstance(a, argparse._SubParsersAction)).choices


def _module_mains():
    out = set()
    for f in sorted((ROOT / "master").rglob("*.py")):
        rel = f.relative_to(ROOT / "master").with_suffix("")
        mod = ".".join(("vrtcosim",) + rel.parts)
        if f.name == "__main__.py":
            out.add(mod)
            continue
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
                    and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__"):
                out.add(mod)
    return out


def uncovered() -> list:
    """What the table misses: commands, options naming files, module entry points, cases."""
    problems = []
    subs = _subparsers()
    for name in COMMANDS:
        if name not in OUTPUT_OPTIONS and name not in WRITES_NOTHING:
            problems.append(f"command {name!r}: not in OUTPUT_OPTIONS nor WRITES_NOTHING")
            continue
        outs, known = OUTPUT_OPTIONS.get(name, {}), NOT_OUTPUTS.get(name, set())
        for a in subs[name]._actions:
            opt = a.option_strings[0] if a.option_strings else a.dest
            if _path_like(a) and opt not in outs and opt not in known:
                problems.append(f"command {name!r}: option {opt!r} may name a file: an output (OUTPUT_OPTIONS) "
                                f"or not (NOT_OUTPUTS)?")
        for opt in outs:
            if f"{name} {opt}" not in CASES:
                problems.append(f"command {name!r}: output {opt!r} has no hostile cases (CASES)")
    for name in set(OUTPUT_OPTIONS) | set(WRITES_NOTHING):
        if name not in COMMANDS:
            problems.append(f"command {name!r} in the table is not a command")
    for mod in sorted(_module_mains() ^ set(MODULE_MAINS)):
        problems.append(f"module entry point {mod!r}: " + ("not in MODULE_MAINS" if mod not in MODULE_MAINS
                                                            else "in MODULE_MAINS but has none"))
    for mod, outs in MODULE_MAINS.items():
        if isinstance(outs, dict):
            problems += [f"module {mod!r}: output {o!r} has no hostile cases" for o in outs
                         if f"{mod} {o}" not in CASES]
    return problems


# --------------------------------------------------------------------------- the cases
# Each case: argv (placeholders: {t} the target; {d} the test's folder; {fmus}, {results}, {record},
# {ssv}, {ssp}, {summary}, {docs}: fixtures), ``what``: how the message names the target, ``kind``,
# ``inside``: a file the folder output writes (a link planted there), ``sub``: a subfolder it writes,
# ``inputs``: {name: argv with {t} = that input}, ``twins``: [argv with two outputs on {t}].
CLAIMS = ["-m", "vrtcosim.experiments.claims"]
PATCH = ["-m", "vrtcosim.fmu_build.pythonfmu_patch"]
CASES = {
    "build --out": dict(kind="folder", what="FMU folder", inside="Thruster.fmu",
                        argv=["build", "--out", "{t}", "--unit", "thruster", "--no-validate"]),
    "run --out": dict(kind="file", what="--out", argv=["run", "--fmu-dir", "{fmus}", "--stop", "0.05", "--out", "{t}",
                                                        "--quiet"],
                      inputs={"--params": ["run", "--fmu-dir", "{fmus}", "--params", "{t}", "--stop", "0.05",
                                           "--out", "{t}"],
                              "system": ["run", "{t}", "--stop", "0.05", "--out", "{t}"]}),
    "run sidecar": dict(kind="file", what="sidecar", argv=["run", "--fmu-dir", "{fmus}", "--stop", "0.05", "--out",
                                                           "{t-json}", "--quiet"],
                        inputs={"--params": ["run", "--fmu-dir", "{fmus}", "--params", "{t}", "--stop", "0.05",
                                             "--out", "{t-json}"]}),
    "plot --out": dict(kind="file", what="--out", argv=["plot", "{results}", "--out", "{t}"],
                       inputs={"csv": ["plot", "{t}", "--out", "{t}"],
                               "sidecar": ["plot", "{results}", "--out", "{t}"]}),
    "export-ssp --out": dict(kind="file", what="--out", argv=["export-ssp", "--fmu-dir", "{fmus}", "--out", "{t}"],
                             inputs={"--params": ["export-ssp", "--fmu-dir", "{fmus}", "--params", "{t}", "--out",
                                                  "{t}"]}),
    "design --out": dict(kind="file", what="--out", argv=["design", "--out", "{t}"],
                         inputs={"--params": ["design", "--params", "{t}", "--out", "{t}"],
                                 "--system": ["design", "--system", "{t}", "--out", "{t}"]}),
    "fit-thruster --out": dict(kind="file", what="--out", argv=["fit-thruster", "{record}", "--out", "{t}"],
                               inputs={"csv": ["fit-thruster", "{t}", "--out", "{t}"]},
                               twins=[["fit-thruster", "{record}", "--out", "{t}", "--report", "{t}"]]),
    "fit-thruster --report": dict(kind="file", what="--report",
                                  argv=["fit-thruster", "{record}", "--out", "{d}/p.ssv", "--report", "{t}"],
                                  inputs={"csv": ["fit-thruster", "{t}", "--out", "{d}/p.ssv", "--report", "{t}"]},
                                  twins=[["fit-thruster", "{record}", "--out", "{d}/p.ssv", "--report", "{t}",
                                          "--plot", "{t}"]]),
    "fit-thruster --plot": dict(kind="file", what="--plot",
                                argv=["fit-thruster", "{record}", "--out", "{d}/p.ssv", "--plot", "{t}"],
                                inputs={"csv": ["fit-thruster", "{t}", "--out", "{d}/p.ssv", "--plot", "{t}"]},
                                twins=[["fit-thruster", "{record}", "--out", "{t}", "--plot", "{t}"]]),
    "transient --out": dict(kind="folder", what="--out", inside="transient.json", argv=["transient", "--out", "{t}"]),
    "filter-design --out": dict(kind="folder", what="--out", inside="filter_design.json",
                                argv=["filter-design", "--out", "{t}"]),
    "freqresp --out": dict(kind="folder", what="--out", inside="open_loop.json",
                           argv=["freqresp", "--out", "{t}", "--quick", "--workers", "0", "--no-progress"]),
    "disturbance --out": dict(kind="folder", what="--out", inside="disturbance.json",
                              argv=["disturbance", "--out", "{t}", "--workers", "0", "--no-progress"]),
    "reproduce --out": dict(kind="folder", what="--out", inside="summary.json", sub="transient",
                            argv=["reproduce", "--out", "{t}", "--quick", "--workers", "0", "--no-progress"]),
    "explore --out": dict(kind="folder", what="--out", inside="explore.json",
                          argv=["explore", "--out", "{t}", "--quick", "--workers", "0", "--no-progress"]),
    "explore --resume": dict(kind="folder", what="--out", inside="cases.jsonl",
                             argv=["explore", "--resume", "{t}", "--workers", "0", "--no-progress"]),
    "explore --summarize": dict(kind="folder", what="--out", inside="explore.json",
                                argv=["explore", "--summarize", "{t}"]),
    "diagram --out": dict(kind="file", what="--out", argv=["diagram", "--out", "{t}"],
                          inputs={"system": ["diagram", "{ssp-folder}", "--out", "{t}"]}),
    # --fmu-dir: the FMUs missing (or unreadable) there are built into it
    "run --fmu-dir": dict(kind="folder", what="FMU folder", inside="Thruster.fmu",
                          argv=["run", "--fmu-dir", "{t}", "--stop", "0.05", "--out", "{d}/r.csv", "--quiet"]),
    "export-ssp --fmu-dir": dict(kind="folder", what="FMU folder", inside="Thruster.fmu",
                                 argv=["export-ssp", "--fmu-dir", "{t}", "--out", "{d}/s.ssp"]),
    "freqresp --fmu-dir": dict(kind="folder", what="FMU folder", inside="Thruster.fmu",
                               argv=["freqresp", "--fmu-dir", "{t}", "--out", "{d}/o", "--quick", "--workers", "0",
                                     "--no-progress"]),
    "disturbance --fmu-dir": dict(kind="folder", what="FMU folder", inside="Thruster.fmu",
                                  argv=["disturbance", "--fmu-dir", "{t}", "--out", "{d}/o", "--workers", "0",
                                        "--no-progress"]),
    "reproduce --fmu-dir": dict(kind="folder", what="FMU folder", inside="Thruster.fmu",
                                argv=["reproduce", "--fmu-dir", "{t}", "--out", "{d}/o", "--quick", "--workers", "0",
                                      "--no-progress"]),
    "explore --fmu-dir": dict(kind="folder", what="FMU folder", inside="Thruster.fmu",
                              argv=["explore", "--fmu-dir", "{t}", "--out", "{d}/o", "--quick", "--workers", "0",
                                    "--no-progress"]),
    "vrtcosim.experiments.claims --out": dict(kind="folder", what="--out", inside="claims.json",
                                              argv=CLAIMS + ["--summary", "{summary}", "--out", "{t}"],
                                              inputs={"--summary": CLAIMS + ["--summary", "{t}", "--out",
                                                                             "{t-parent}"]},
                                              twins=[CLAIMS + ["--summary", "{summary}", "--out", "{t-parent}",
                                                               "--docs", "{t}"]]),
    "vrtcosim.experiments.claims --docs": dict(kind="file", what="--docs",
                                               argv=CLAIMS + ["--summary", "{summary}", "--docs", "{t}"],
                                               inputs={"--summary": CLAIMS + ["--summary", "{t}", "--docs", "{t}"]}),
    "vrtcosim.fmu_build.pythonfmu_patch FMU": dict(kind="file", what="FMU", argv=PATCH + ["{t}"]),
}


def _run(argv, capsys):
    """(exit code, stderr) of a command in-process: ``vrtcosim ...`` or ``python -m module ...``."""
    argv = [str(a) for a in argv]
    try:
        if argv[0] == "-m" and argv[1] == "vrtcosim.experiments.claims":
            from vrtcosim.experiments import claims

            rc = claims.main(argv[2:])
        elif argv[0] == "-m" and argv[1] == "vrtcosim.fmu_build.pythonfmu_patch":
            from vrtcosim.fmu_build import pythonfmu_patch

            rc = pythonfmu_patch.main(argv[2:])
        else:
            rc = main(argv)
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


@pytest.fixture(scope="module")
def world(built_fmus, fmu_dir, tmp_path_factory):
    """The inputs the commands read, made once: a run's CSV and sidecar, a load-cell record, a parameter set,
    an SSP and its unzipped folder, a summary.json."""
    import zipfile

    d = tmp_path_factory.mktemp("world")
    results = d / "r.csv"
    assert main(["run", "--fmu-dir", str(fmu_dir), "--stop", "0.05", "--out", str(results), "--quiet"]) == 0
    record = d / "rec.csv"
    t = np.arange(0, 1, 0.01)
    record.write_text("time,thrust,voltage\n" + "".join(f"{a!r},0.1,1.0\n" for a in map(float, t)))
    ssv = d / "p.ssv"
    assert main(["design", "--out", str(ssv)]) == 0
    ssp = d / "s.ssp"
    assert main(["export-ssp", "--fmu-dir", str(fmu_dir), "--out", str(ssp)]) == 0
    folder = d / "fs"
    with zipfile.ZipFile(ssp) as z:
        z.extractall(folder)
    (folder / "resources" / "picture.svg").write_text("<svg/>\n")  # a file of the folder SSP: an input
    summary = d / "summary.json"
    shutil.copy(ROOT / "docs" / "data" / "summary.json", summary)
    fmu = d / "Thruster.fmu"
    shutil.copy(built_fmus["thruster"], fmu)
    return {"fmus": fmu_dir, "results": results, "record": record, "ssv": ssv, "ssp": ssp, "ssp-folder": folder,
            "summary": summary, "fmu": fmu}


def _argv(template, target: Path, tmp_path: Path, world) -> list:
    subs = dict(world, t=target, d=tmp_path, **{"t-json": str(target)[:-5] if str(target).endswith(".json")
                                                else target, "t-parent": target.parent})
    return [a.format(**subs) if "{" in a else a for a in template]


def _file_target(case: str, tmp_path: Path) -> Path:
    if case == "run sidecar":
        return tmp_path / "out.csv.json"
    if case == "diagram --out":
        return tmp_path / "out.svg"
    return tmp_path / "out.x"


FILE_CASES = [c for c, v in CASES.items() if v["kind"] == "file"]
FOLDER_CASES = [c for c, v in CASES.items() if v["kind"] == "folder"]


def _victim(tmp_path: Path) -> Path:
    v = tmp_path / "victim"
    v.write_text("precious\n")
    return v


# --------------------------------------------------------------------------- the tests


def test_the_table_covers_every_command_option_and_module_that_writes():
    problems = uncovered()
    assert not problems, "\n".join(problems)


def test_a_new_command_or_output_option_missing_from_the_table_is_found(monkeypatch):
    def setup(p):
        p.add_argument("--out", type=Path)
        return lambda args: 0

    monkeypatch.setitem(COMMANDS, "new-writer", ("writes something", setup))
    monkeypatch.setitem(OUTPUT_OPTIONS, "plot", {})  # as if plot --out were new
    found = uncovered()
    assert "command 'new-writer': not in OUTPUT_OPTIONS nor WRITES_NOTHING" in found, found
    assert any("command 'plot': option '--out' may name a file" in f for f in found), found


@pytest.mark.parametrize("case", FILE_CASES)
def test_a_planted_symlink_at_a_file_target_is_never_written_through(case, world, tmp_path, capsys):
    victim = _victim(tmp_path)
    target = _file_target(case, tmp_path)
    target.symlink_to(victim)
    rc, err = _run(_argv(CASES[case]["argv"], target, tmp_path, world), capsys)
    what = CASES[case]["what"]
    assert rc != 0 and f"{what} '{target}' is a symbolic link" in err, err
    assert victim.read_text() == "precious\n" and target.is_symlink()


@pytest.mark.parametrize("case", FILE_CASES)
def test_a_fifo_at_a_file_target_is_refused_without_hanging(case, world, tmp_path, capsys):
    target = _file_target(case, tmp_path)
    os.mkfifo(target)
    rc, err = _run(_argv(CASES[case]["argv"], target, tmp_path, world), capsys)
    what = CASES[case]["what"]
    assert rc != 0 and f"{what} '{target}' exists and is not a regular file (a FIFO)" in err, err


@pytest.mark.parametrize("case", FOLDER_CASES)
def test_a_fifo_as_a_folder_output_is_refused_without_hanging(case, world, tmp_path, capsys):
    target = tmp_path / "out"
    os.mkfifo(target)
    rc, err = _run(_argv(CASES[case]["argv"], target, tmp_path, world), capsys)
    what = CASES[case]["what"]
    assert rc != 0 and f"{what} '{target}' exists and is not a folder (a FIFO)" in err, err


def _with_earlier_run(case, folder: Path, world):
    """A folder the command could read (an earlier explore run for --resume/--summarize)."""
    folder.mkdir()
    if case in ("explore --resume", "explore --summarize"):
        (folder / "explore.json").write_text("{}\n")


@pytest.mark.parametrize("case", FOLDER_CASES)
def test_a_symlink_planted_at_a_file_inside_a_folder_output_is_never_written_through(case, world, tmp_path, capsys):
    victim = _victim(tmp_path)
    folder = tmp_path / "out"
    _with_earlier_run(case, folder, world)
    inside = folder / CASES[case]["inside"]
    if inside.exists():
        inside.unlink()
    inside.symlink_to(victim)
    rc, err = _run(_argv(CASES[case]["argv"], folder, tmp_path, world), capsys)
    assert rc != 0 and f"'{inside}' is a symbolic link" in err, err
    assert len([ln for ln in err.splitlines() if "error" in ln]) == 1 and "Traceback" not in err, err  # one line
    assert victim.read_text() == "precious\n" and inside.is_symlink()
    assert not (tmp_path / "o").exists()  # an output folder named beside an FMU folder refused: nothing left


@pytest.mark.parametrize("case", [c for c in FOLDER_CASES if CASES[c].get("sub")])
def test_a_symlinked_subfolder_of_a_folder_output_is_never_written_through(case, world, tmp_path, capsys):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    victim = elsewhere / "transient.json"
    victim.write_text("precious\n")
    folder = tmp_path / "out"
    folder.mkdir()
    sub = folder / CASES[case]["sub"]
    sub.symlink_to(elsewhere)
    rc, err = _run(_argv(CASES[case]["argv"], folder, tmp_path, world), capsys)
    assert rc != 0 and f"'{sub}' is a symbolic link (to '{elsewhere}') inside the output folder" in err, err
    assert victim.read_text() == "precious\n" and [p.name for p in elsewhere.iterdir()] == ["transient.json"]


def test_a_symlinked_parent_folder_the_user_named_is_followed(world, tmp_path, capsys):
    real = tmp_path / "scratch"
    real.mkdir()
    link = tmp_path / "results"
    link.symlink_to(real)  # results -> /scratch/results: the user's own layout
    rc, err = _run(["run", "--fmu-dir", world["fmus"], "--stop", "0.05", "--out", link / "r.csv", "--quiet"], capsys)
    assert rc == 0 and (real / "r.csv").is_file() and (real / "r.csv.json").is_file(), err
    rc, err = _run(["filter-design", "--out", link], capsys)  # the output folder itself a link to a folder
    assert rc == 0 and (real / "filter_design.json").is_file() and (real / "vrtcosim-manifest.json").is_file(), err


INPUT_CASES = [(c, i) for c, v in CASES.items() for i in v.get("inputs", {})]
#: which fixture each input case puts at the target (copied, so the fixture itself is never at risk)
INPUT_OF = {"--params": "ssv", "system": "ssp", "csv": "record", "--system": "ssp", "--summary": "summary"}


@pytest.mark.parametrize("case, input_", INPUT_CASES)
def test_an_input_of_the_command_as_the_target_is_refused(case, input_, world, tmp_path, capsys):
    spec = CASES[case]
    if case == "plot --out":
        victim = world["results"] if input_ == "csv" else Path(str(world["results"]) + ".json")
        target = victim
    elif case == "diagram --out":
        victim = target = world["ssp-folder"] / "resources" / "picture.svg"
    elif case == "run sidecar":
        target = tmp_path / "p.csv.json"  # the run's --params under the sidecar's name
        shutil.copy(world["ssv"], target)
        victim = target
    elif case == "vrtcosim.experiments.claims --out":
        (tmp_path / "c").mkdir()
        target = victim = tmp_path / "c" / "claims.json"  # the summary where the claims are written
        shutil.copy(world["summary"], target)
    else:
        src = {"record": world["record"], "ssv": world["ssv"], "ssp": world["ssp"], "summary": world["summary"]}[
            INPUT_OF[input_]]
        target = victim = tmp_path / src.name
        shutil.copy(src, target)
    before = victim.read_bytes()
    rc, err = _run(_argv(spec["inputs"][input_], target, tmp_path, world), capsys)
    assert rc != 0 and "is an input of this run" in err and f"'{target}'" in err, err
    assert victim.read_bytes() == before


TWIN_CASES = [(c, k) for c, v in CASES.items() for k in range(len(v.get("twins", [])))]


@pytest.mark.parametrize("case, k", TWIN_CASES)
def test_two_outputs_of_one_command_on_one_path_are_refused(case, k, world, tmp_path, capsys):
    target = tmp_path / "both.x"
    if case == "vrtcosim.experiments.claims --out":
        (tmp_path / "c").mkdir()
        target = tmp_path / "c" / "claims.md"  # --docs where --out writes claims.md
        target.write_text("<!-- the user's page -->\n")
    before = target.read_bytes() if target.exists() else None
    rc, err = _run(_argv(CASES[case]["twins"][k], target, tmp_path, world), capsys)
    assert rc != 0 and f"'{target}' is also" in err and "refusing to write one file twice" in err, err
    assert (target.read_bytes() if target.exists() else None) == before
