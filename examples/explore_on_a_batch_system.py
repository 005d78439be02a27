"""``vrtcosim explore`` on a SLURM or PBS cluster through dask-jobqueue (docs/explore.md, "On a cluster").

This script is the batch job of the *client*: it starts a Dask scheduler in its own process, asks the
batch system for worker jobs (one single-threaded worker per job, as the sweep assumes) and runs the
map with ``--scheduler`` pointed at it.  Run it where jobs can be submitted (a login node, or inside a
long, cheap job of its own); rerun it after a wall-time kill and it resumes the folder.

    pip install 'vrtcosim[cluster]'          # dask-jobqueue
    vrtcosim build                           # once: build/fmus/*.fmu (shipped to every worker)
    python examples/explore_on_a_batch_system.py --system slurm --jobs 64 --out results/explore

Not run here (no batch system on the development machine): ``make_cluster`` and the job script it
writes are checked by tests/test_jobqueue.py; the sweep itself by the multi-process cluster tests.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

#: one worker job: one core, one process, one thread; 2 GiB is ample (a worker holds one batch of
#: cases and the extracted FMUs); the wall time is per worker job, the client resumes what is lost
JOB = {"cores": 1, "processes": 1, "memory": "2GiB", "walltime": "04:00:00"}


def make_cluster(system: str, queue=None, account=None, **overrides):
    """A dask-jobqueue SLURMCluster or PBSCluster of single-threaded worker jobs (no job submitted yet).

    SLURM: ``--signal=TERM@120`` asks for SIGTERM two minutes before the wall time, so a worker leaves
    cleanly and the scheduler moves its batch elsewhere instead of waiting for a dead one."""
    import dask_jobqueue

    opts = dict(JOB, queue=queue, account=account, scheduler_options={"dashboard_address": ":0"})
    if system == "slurm":
        opts["job_extra_directives"] = ["--signal=TERM@120"]
        cls = dask_jobqueue.SLURMCluster
    elif system == "pbs":
        cls = dask_jobqueue.PBSCluster
    else:
        raise ValueError(f"--system {system!r}: slurm or pbs")
    opts.update(overrides)
    return cls(**opts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--system", choices=["slurm", "pbs"], required=True)
    ap.add_argument("--jobs", type=int, default=16, help="worker jobs at most (adaptive, default 16)")
    ap.add_argument("--queue", default=None)
    ap.add_argument("--account", default=None)
    ap.add_argument("--out", type=Path, default=Path("results/explore"))
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    cluster = make_cluster(a.system, a.queue, a.account)
    cluster.adapt(minimum=1, maximum=a.jobs)
    where = ["--resume", str(a.out)] if (a.out / "sweep.json").exists() else ["--out", str(a.out)]
    cmd = [sys.executable, "-m", "vrtcosim.cli", "explore", *where, "--scheduler", cluster.scheduler_address]
    if a.quick:
        cmd.append("--quick")
    try:
        return subprocess.call(cmd)
    finally:
        cluster.close()


if __name__ == "__main__":
    sys.exit(main())
