"""The one safe writer and reader (vrtcosim.files) and the commands that write and read through it.

Each case asserts the exit code (or the exception), the message naming the thing at fault, and what is
on disk afterwards: the victim unchanged, the sidecar's outcome and row count true.
"""
import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from vrtcosim.cli import main
from vrtcosim.files import (
    JOURNAL,
    MANIFEST,
    InputError,
    OutputError,
    StreamFile,
    check_output,
    folder_state,
    lock_folder,
    output_folder,
    read_input,
    read_text,
    write_bytes,
    write_text,
)

PY = sys.executable


def rc_of(capsys, *argv):
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


# ============================================================ writer: targets refused


def test_a_symlink_target_is_refused_and_its_victim_kept(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    link = tmp_path / "out.json"
    link.symlink_to(victim)
    with pytest.raises(OutputError, match=r"output '.*out\.json' is a symbolic link"):
        write_text(link, "{}")
    assert victim.read_text() == "precious\n" and link.is_symlink()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


def test_a_fifo_or_device_target_is_refused(tmp_path):
    fifo = tmp_path / "f.csv"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match=r"'.*f\.csv' exists and is not a regular file \(a FIFO\)"):
        write_bytes(fifo, b"x")
    with pytest.raises(OutputError, match=r"not a regular file \(a FIFO\)"):
        StreamFile(fifo)  # opened non-blocking: no hang waiting for a reader
    with pytest.raises(OutputError, match=r"'/dev/null' exists and is not a regular file \(a character device\)"):
        check_output("/dev/null")


def test_a_member_of_a_folder_input_is_an_input(tmp_path):
    d = tmp_path / "fs"
    d.mkdir()
    (d / "SystemStructure.ssd").write_text("<ssd/>")
    with pytest.raises(OutputError, match=r"--out '.*SystemStructure\.ssd' is an input of this run "
                                          r"\('.*SystemStructure\.ssd' \(in '.*fs'\)\)"):
        check_output(d / "SystemStructure.ssd", [d])
    assert (d / "SystemStructure.ssd").read_text() == "<ssd/>"
    check_output(d / "results.csv", [d])  # a new file beside the members is fine


def test_one_output_twice_is_refused(tmp_path):
    with pytest.raises(OutputError, match=r"--report '.*r\.json' is also --out of this command"):
        check_output(tmp_path / "r.json", outputs=[(tmp_path / "r.json", "--out")], what="--report")


def test_replace_at_end_keeps_the_old_file_on_an_error(tmp_path):
    from vrtcosim.files import replace_at_end

    p = write_text(tmp_path / "t.csv", "old\n")
    with pytest.raises(RuntimeError):
        with replace_at_end(p, "w") as f:
            f.write("half")
            raise RuntimeError("boom")
    assert p.read_text() == "old\n" and sorted(x.name for x in tmp_path.iterdir()) == ["t.csv"]


# ============================================================ writer: streamed rows


def test_a_write_error_cuts_the_stream_back_to_the_last_whole_row(tmp_path):
    s = StreamFile(tmp_path / "r.csv")
    s.write_rows(["time,x"], count=False)
    s.write_rows(["0.0,1.0", "0.1,2.0"])
    real = s._write

    def full(buf):  # the disk fills in the middle of a row
        real(bytes(buf[:5]))
        raise OSError(errno.ENOSPC, "No space left on device")

    s._write = full
    with pytest.raises(OutputError, match=r"cannot write '.*r\.csv': No space left on device"):
        s.write_rows(["0.2,3.0", "0.3,4.0"])
    s.close()
    assert (tmp_path / "r.csv").read_text() == "time,x\n0.0,1.0\n0.1,2.0\n" and s.rows == 2


def test_a_second_writer_of_a_stream_is_refused(tmp_path):
    s = StreamFile(tmp_path / "r.csv")
    try:
        with pytest.raises(OutputError, match=rf"'.*r\.csv' is being written by pid {os.getpid()}"):
            StreamFile(tmp_path / "r.csv")
    finally:
        s.close()


# ============================================================ writer: folders


def test_the_folder_lock_has_no_file_and_excludes_another_process(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    holder = subprocess.Popen([PY, "-c", textwrap.dedent(f"""
        import sys, time
        from vrtcosim.files import lock_folder
        with lock_folder({str(d)!r}):
            print("held", flush=True)
            time.sleep(60)
    """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputError, match=rf"'{d}' is being written by pid {holder.pid}"):
            with lock_folder(d):
                pass
        assert list(d.iterdir()) == []  # nothing to unlink: the lock is on the folder itself
    finally:
        holder.kill()
        holder.wait()
    with lock_folder(d):  # released with its holder
        pass


def test_an_interrupted_command_leaves_its_folder_marked_incomplete(tmp_path):
    d = tmp_path / "out"
    with output_folder(d):
        write_text(d / "a.csv", "1\n")
        write_text(d / "b.csv", "1\n")
    assert folder_state(d) == "complete"
    assert [f["name"] for f in json.loads((d / MANIFEST).read_text())["files"]] == ["a.csv", "b.csv"]
    p = subprocess.Popen([PY, "-c", textwrap.dedent(f"""
        import time
        from vrtcosim.files import output_folder, write_text
        with output_folder({str(d)!r}):
            write_text({str(d / "a.csv")!r}, "2\\n")
            print("wrote", flush=True)
            time.sleep(60)
    """)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "wrote"
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert folder_state(d) == "incomplete" and not (d / MANIFEST).exists()  # never looks complete
    journal = json.loads((d / JOURNAL).read_text())
    assert journal["state"] == "incomplete" and journal["files"] == ["a.csv"] and "b.csv" in journal["previous"]
    with output_folder(d):  # the next run: b.csv (the first run's) does not survive beside its files
        write_text(d / "c.csv", "3\n")
    assert sorted(x.name for x in d.iterdir()) == ["c.csv", MANIFEST]
    m = json.loads((d / MANIFEST).read_text())
    assert [f["name"] for f in m["files"]] == ["c.csv"] and sorted(m["removed_stale"]) == ["a.csv", "b.csv"]


def test_a_command_failing_before_it_writes_leaves_the_folder_as_it_was(tmp_path):
    d = tmp_path / "out"
    with output_folder(d):
        write_text(d / "a.csv", "1\n")
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    with pytest.raises(ValueError):
        with output_folder(d):
            raise ValueError("bad --designs")
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before
    with pytest.raises(ValueError):
        with output_folder(tmp_path / "new"):
            raise ValueError("bad --designs")
    assert not (tmp_path / "new").exists()
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("mine\n")
    with output_folder(user):
        write_text(user / "a.csv", "1\n")
    assert (user / "notes.txt").read_text() == "mine\n"  # never named by a manifest: never removed


def test_a_manifest_naming_paths_outside_its_folder_removes_nothing_there(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    (d / MANIFEST).write_text(json.dumps({"files": [{"name": "../victim"}, {"name": "/etc/passwd"}, 3]}))
    with output_folder(d):
        write_text(d / "a.csv", "1\n")
    assert victim.read_text() == "precious\n"


def test_experiment_symlink_in_the_out_folder_is_refused(tmp_path, capsys):
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    d = tmp_path / "fd"
    d.mkdir()
    (d / "filter_design.json").symlink_to(victim)
    rc, err = rc_of(capsys, "filter-design", "--out", d)
    assert rc != 0 and f"'{d / 'filter_design.json'}' is a symbolic link" in err, err
    assert victim.read_text() == "precious\n" and (d / "filter_design.json").is_symlink()
    # refused before the work: nothing written, the folder as it was (no journal, no manifest)
    assert folder_state(d) == "unknown" and [p.name for p in d.iterdir()] == ["filter_design.json"]


# ============================================================ symlinked folders: the user's followed, planted ones not


def test_a_symlinked_parent_the_user_named_is_followed(tmp_path):
    real = tmp_path / "scratch" / "results"
    real.mkdir(parents=True)
    (tmp_path / "results").symlink_to(real)  # the user's own layout: results -> /scratch/results
    write_text(tmp_path / "results" / "r.json", "{}")
    assert (real / "r.json").read_text() == "{}" and (tmp_path / "results").is_symlink()
    sf = StreamFile(tmp_path / "results" / "sub" / "r.csv")  # a subfolder created through the user's link
    sf.write_rows(["time", "0.0"])
    sf.close()
    assert (real / "sub" / "r.csv").read_text() == "time\n0.0\n"


def test_a_symlinked_output_folder_the_user_named_is_followed(tmp_path):
    real = tmp_path / "scratch"
    real.mkdir()
    (tmp_path / "results").symlink_to(real)
    with output_folder(tmp_path / "results"):
        write_text(tmp_path / "results" / "sub" / "a.json", "{}")
    assert (real / "sub" / "a.json").read_text() == "{}" and folder_state(real) == "complete"
    assert json.loads((real / MANIFEST).read_text())["files"][0]["name"] == "sub/a.json"


def test_a_symlinked_subfolder_inside_an_output_folder_is_refused_before_any_work(tmp_path):
    victim = tmp_path / "elsewhere"
    victim.mkdir()
    (victim / "transient.json").write_text("precious\n")
    res = tmp_path / "results"
    res.mkdir()
    (res / "transient").symlink_to(victim)  # planted: results/transient -> ~/x
    with pytest.raises(OutputError, match=r"'.*results/transient' is a symbolic link \(to .*elsewhere'\) inside the "
                                          r"output folder; refusing to write through it"):
        with output_folder(res):
            raise AssertionError("the work ran")
    assert (victim / "transient.json").read_text() == "precious\n" and folder_state(res) == "unknown"


def test_a_symlink_planted_inside_an_output_folder_while_it_is_written_is_never_followed(tmp_path):
    victim = tmp_path / "elsewhere"
    victim.mkdir()
    (victim / "transient.json").write_text("precious\n")
    res = tmp_path / "results"
    with output_folder(res):
        write_text(res / "a.json", "{}")
        (res / "transient").symlink_to(victim)  # planted while the command runs
        with pytest.raises(OutputError, match=r"'.*results/transient' is a symbolic link inside the output folder"):
            write_text(res / "transient" / "transient.json", "{}")
        with pytest.raises(OutputError, match=r"is a symbolic link"):
            StreamFile(res / "transient" / "transient.json")
        (res / "transient").unlink()
        (res / "transient").mkdir()
        write_text(res / "transient" / "transient.json", "{}")
    assert (victim / "transient.json").read_text() == "precious\n"
    assert (res / "transient" / "transient.json").read_text() == "{}" and folder_state(res) == "complete"


def test_a_subfolder_swapped_for_a_symlink_loses_no_file_where_it_points_as_stale(tmp_path):
    res = tmp_path / "results"
    with output_folder(res):
        write_text(res / "sub" / "fig.png", "old")
    victim = tmp_path / "elsewhere"
    victim.mkdir()
    (victim / "fig.png").write_text("precious\n")
    import shutil

    shutil.rmtree(res / "sub")
    (res / "sub").symlink_to(victim)  # the earlier run's sub/fig.png now names the victim
    with pytest.raises(OutputError, match="is a symbolic link"):
        with output_folder(res):
            pass
    (res / "sub").unlink()
    (res / "sub").mkdir()
    with output_folder(res):
        (res / "sub").rmdir()
        (res / "sub").symlink_to(victim)  # planted after the start: the stale sub/fig.png is not removed there
    assert (victim / "fig.png").read_text() == "precious\n"


# ============================================================ commands: outputs onto inputs


@pytest.fixture(scope="module")
def folder_ssp(built_fmus, fmu_dir, tmp_path_factory):
    d = tmp_path_factory.mktemp("fs")
    out = d / "s.ssp"
    assert main(["export-ssp", "--fmu-dir", str(fmu_dir), "--out", str(out)]) == 0
    fs = d / "fs"
    with zipfile.ZipFile(out) as z:
        z.extractall(fs)
    return fs


def test_run_out_onto_a_folder_ssp_member_is_refused(folder_ssp, tmp_path, capsys):
    ssd = folder_ssp / "SystemStructure.ssd"
    before = ssd.read_bytes()
    rc, err = rc_of(capsys, "run", folder_ssp, "--stop", "0.1", "--out", ssd)
    assert rc != 0 and f"--out '{ssd}' is an input of this run" in err, err
    assert ssd.read_bytes() == before and not Path(str(ssd) + ".json").exists()


def test_run_sidecar_onto_an_input_is_refused(built_fmus, fmu_dir, tmp_path, capsys):
    from vrtcosim.ssp import write_ssv

    side = write_ssv(tmp_path / "r.json", {"K_MC": 5.0})  # the parameter set is where --out r puts its sidecar
    before = side.read_bytes()
    rc, err = rc_of(capsys, "run", "--params", side, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", tmp_path / "r")
    assert rc != 0 and f"sidecar '{side}' is an input of this run" in err, err
    assert side.read_bytes() == before and not (tmp_path / "r").exists()


def test_a_torn_row_never_reaches_the_run_csv_and_the_sidecar_counts_rows_on_disk(built_fmus, fmu_dir, tmp_path):
    from vrtcosim.design import default_system
    from vrtcosim.engine.execution import Execution
    from vrtcosim.engine.recording import read_csv, read_sidecar

    def full(buf):
        os.write(ex.writer._f.fd, bytes(buf[: len(buf) - 3]))  # all but the end of the last row
        raise OSError(errno.ENOSPC, "No space left on device")

    def fill(ex, t_end):
        if t_end >= 200_000_000 and ex.writer._f._write is not full:
            ex.writer.flush()
            ex.writer._f._write = full
        return False

    csv = tmp_path / "r.csv"
    ex = Execution(default_system(fmu_dir, stop=0.5), output=csv, callbacks=[fill])
    with pytest.raises(OutputError, match="No space left on device"):
        ex.run()
    ex.close()
    side, data = read_sidecar(csv), read_csv(csv)
    assert side["outcome"] == "failed" and side["rows"] == len(data) and len(ex._rows) > len(data)
    assert csv.read_bytes().endswith(b"\n") and np.all(np.diff(data["time"]) > 0)


# ============================================================ fit-thruster


def _record(path, header="time,thrust,voltage", bom=False):
    t = np.arange(0, 4, 1 / 500)
    v = np.where(t < 2, 0.0, 2.0)
    lines = [header] + [f"{float(a)!r},{0.01 * float(b)!r},{float(b)!r}" for a, b in zip(t, v)]
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + ("\n".join(lines) + "\n").encode())
    return path


def test_fit_thruster_out_onto_its_record_is_refused(tmp_path, capsys):
    rec = _record(tmp_path / "rec.csv")
    before = rec.read_bytes()
    rc, err = rc_of(capsys, "fit-thruster", rec, "--out", rec)
    assert rc != 0 and f"--out '{rec}' is an input of this run" in err, err
    assert rec.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["rec.csv"]
    rc, err = rc_of(capsys, "fit-thruster", rec, "--out", tmp_path / "p.ssv", "--report", tmp_path / "p.ssv")
    assert rc != 0 and f"--out '{tmp_path / 'p.ssv'}' is also --report of this command" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.csv"]


def test_fit_thruster_aliased_columns_are_refused_naming_both(tmp_path, capsys):
    rec = tmp_path / "rec.csv"
    t = np.arange(0, 1, 0.01)
    rec.write_text("t,time,thrust,voltage\n" + "".join(f"{a},{a},0.1,1.0\n" for a in t))
    rc, err = rc_of(capsys, "fit-thruster", rec, "--out", tmp_path / "p.ssv")
    assert rc != 0 and "columns 't' and 'time' both mean 'time'" in err and str(rec) in err, err
    assert not (tmp_path / "p.ssv").exists()


def test_load_cell_record_with_a_bom_is_read(tmp_path):
    from vrtcosim.experiments.fit import read_loadcell_csv

    r = read_loadcell_csv(_record(tmp_path / "rec.csv", bom=True))
    assert len(r.time) == 2000 and r.thrust[-1] == pytest.approx(0.02)


# ============================================================ reader


def test_reader_refuses_what_is_not_a_regular_file(tmp_path):
    fifo = tmp_path / "k"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match=r"--key-file '.*k' is a FIFO, not a regular file"):
        read_input(fifo, what="--key-file")  # no hang: opened non-blocking, checked with fstat
    with pytest.raises(InputError, match=r"--key-file '.*' is a folder, not a regular file"):
        read_input(tmp_path, what="--key-file")
    big = tmp_path / "big"
    big.write_bytes(b"x" * 1000)
    with pytest.raises(InputError, match=r"'.*big' is 1000 bytes, more than the limit 999"):
        read_input(big, max_bytes=999)
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbftime\n")
    assert read_text(tmp_path / "bom.csv") == "time\n"


def test_key_file_fifo_and_huge_are_refused(tmp_path, capsys):
    fifo = tmp_path / "key"
    os.mkfifo(fifo)
    rc, err = rc_of(capsys, "rig", "--listen", "udp://127.0.0.1:0", "--key-file", fifo)
    assert rc == 2 and f"--key-file '{fifo}' is a FIFO, not a regular file" in err, err
    big = tmp_path / "big.key"
    big.write_bytes(b"k" * (1 << 20))
    rc, err = rc_of(capsys, "rig", "--listen", "udp://127.0.0.1:0", "--key-file", big)
    assert rc == 2 and f"--key-file '{big}' is 1048576 bytes, more than the limit" in err, err


def test_a_fifo_in_fmu_dir_is_named_not_waited_on(built_fmus, fmu_dir, tmp_path):
    d = tmp_path / "fmus"
    d.mkdir()
    for p in built_fmus.values():
        (d / p.name).symlink_to(p)
    (d / "Ocean.fmu").unlink()
    os.mkfifo(d / "Ocean.fmu")
    csv = tmp_path / "r.csv"
    r = subprocess.run([PY, "-m", "vrtcosim", "run", "--fmu-dir", str(d), "--stop", "0.1", "--out", str(csv)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and f"FMU '{d / 'Ocean.fmu'}' is a FIFO, not a regular file" in r.stderr, r.stderr
    assert not csv.exists()


def test_a_fifo_as_the_system_or_params_is_named(built_fmus, fmu_dir, tmp_path, capsys):
    fifo = tmp_path / "s.ssp"
    os.mkfifo(fifo)
    rc, err = rc_of(capsys, "run", fifo, "--stop", "0.1", "--out", tmp_path / "r.csv")
    assert rc != 0 and f"SSP '{fifo}' is a FIFO, not a regular file" in err, err
    ssv = tmp_path / "p.ssv"
    os.mkfifo(ssv)
    rc, err = rc_of(capsys, "run", "--params", ssv, "--fmu-dir", fmu_dir, "--stop", "0.1", "--out", tmp_path / "r.csv")
    assert rc == 2 and f"--params '{ssv}' is a FIFO, not a regular file" in err, err
    assert not (tmp_path / "r.csv").exists()


def test_the_sidecar_names_the_seed_applied_not_the_annotations(built_fmus, fmu_dir, tmp_path):
    from vrtcosim.design import default_system
    from vrtcosim.engine.execution import Execution
    from vrtcosim.engine.recording import read_sidecar

    system = default_system(fmu_dir, stop=0.05)
    system.parameters["seed"] = (5, "")  # the bound system parameter and the unit value it sets
    system.units["ocean"].parameters["seed"] = 5
    system.seeds["ocean.seed"] = 999  # what an SSP's Seeds annotation may claim
    csv = tmp_path / "r.csv"
    with Execution(system, output=csv) as ex:
        ex.run()
    assert read_sidecar(csv)["seeds"]["ocean.seed"] == 5


def test_an_input_inside_the_output_folder_is_never_written_or_removed(tmp_path):
    d = tmp_path / "out"
    with output_folder(d):
        write_text(d / "designs.csv", "V_max\n5\n")  # an earlier run's output ...
    designs = d / "designs.csv"
    with output_folder(d, inputs=[designs]):  # ... is this run's input
        with pytest.raises(OutputError, match=r"'.*designs\.csv' is an input of this run"):
            write_text(designs, "x\n")
        write_text(d / "explore.csv", "1\n")
    assert designs.read_text() == "V_max\n5\n"  # not removed as a stale file either


def test_a_killed_experiment_command_leaves_its_folder_marked_incomplete(tmp_path):
    import time

    d = tmp_path / "fd"
    p = subprocess.Popen([PY, "-m", "vrtcosim", "filter-design", "--out", str(d)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    try:
        t0 = time.monotonic()
        while not (d / JOURNAL).exists() and time.monotonic() - t0 < 60 and p.poll() is None:
            time.sleep(0.05)
        p.send_signal(signal.SIGKILL)  # mid-run (it takes several seconds)
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == -signal.SIGKILL
    assert folder_state(d) == "incomplete" and not (d / MANIFEST).exists()
    assert main(["filter-design", "--out", str(d)]) == 0  # the next run completes it
    assert folder_state(d) == "complete" and not (d / JOURNAL).exists()
    names = {f["name"] for f in json.loads((d / MANIFEST).read_text())["files"]}
    assert names == {"filter_design.png", "filter_design.csv", "filter_design.json", "filter_design_unit_wind.csv"}


def test_the_python_api_writes_its_folder_transactionally_too(tmp_path):
    from vrtcosim.files import transactional

    @transactional("out")
    def experiment(out, fail=False):
        write_text(Path(out) / "table.csv", "1\n")
        if fail:
            raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        experiment(tmp_path / "e", fail=True)
    assert folder_state(tmp_path / "e") == "incomplete"
    with output_folder(tmp_path / "e"):  # the command's transaction around the API's: one manifest, at the end
        experiment(tmp_path / "e")
        assert folder_state(tmp_path / "e") == "incomplete"
    assert folder_state(tmp_path / "e") == "complete"


def test_a_non_fmu_in_transients_fmu_dir_is_named(tmp_path, capsys):
    d = tmp_path / "fmus"
    d.mkdir()
    (d / "Thruster.fmu").write_text("precious\n")
    rc, err = rc_of(capsys, "transient", "--fmu-dir", d, "--out", tmp_path / "o")
    assert rc != 0 and f"FMU '{d / 'Thruster.fmu'}' is not a readable FMU (not a zip archive)" in err, err
    assert "BadZipFile" not in err and (d / "Thruster.fmu").read_text() == "precious\n"
    assert not (tmp_path / "o").exists()


def test_a_workers_fmu_cache_in_a_shared_folder_is_never_taken_from_someone_else(built_fmus, tmp_path, monkeypatch):
    from vrtcosim.experiments import sweep

    data = built_fmus["thruster"].read_bytes()
    plugin = sweep.FmuCachePlugin({"Thruster.fmu": data})
    planted = tmp_path / f"vrtcosim_fmus_{plugin.token}"  # the shared name, made first by someone else ...
    planted.mkdir()
    planted.chmod(0o777)  # ... who can write it: any file there could be swapped for theirs
    fake = bytearray(data)
    fake[-100:] = b"x" * 100  # the same size: the old check took it for the right FMU
    (planted / "Thruster.fmu").write_bytes(bytes(fake))
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(sweep, "_WORKER_FMUS", {})
    plugin.setup(None)
    used = Path(sweep._WORKER_FMUS[plugin.token])
    assert used != planted and used.parent == tmp_path and (used.stat().st_mode & 0o077) == 0
    assert (used / "Thruster.fmu").read_bytes() == data and (planted / "Thruster.fmu").read_bytes() == bytes(fake)
    own = tmp_path / "own"  # a folder of this user's own: a file of the right size but other bytes is rewritten
    own.mkdir(mode=0o700)
    (own / f"vrtcosim_fmus_{plugin.token}").mkdir(mode=0o700)
    (own / f"vrtcosim_fmus_{plugin.token}" / "Thruster.fmu").write_bytes(bytes(fake))
    monkeypatch.setenv("TMPDIR", str(own))
    monkeypatch.setattr(sweep, "_WORKER_FMUS", {})
    plugin.setup(None)
    assert sweep._WORKER_FMUS[plugin.token] == str(own / f"vrtcosim_fmus_{plugin.token}")
    assert (own / f"vrtcosim_fmus_{plugin.token}" / "Thruster.fmu").read_bytes() == data
