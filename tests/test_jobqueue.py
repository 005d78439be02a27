"""The dask-jobqueue recipes of docs/explore.md: the cluster objects they construct and the job scripts those
write (no batch system here: nothing is submitted)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("dask_jobqueue")

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "explore_on_a_batch_system.py"


def _example():
    spec = importlib.util.spec_from_file_location("explore_on_a_batch_system", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("system", ["slurm", "pbs"])
def test_the_recipes_job_script_asks_for_one_single_threaded_worker(system):
    ex = _example()
    cluster = ex.make_cluster(system, queue="normal", account="proj42")
    try:
        script = cluster.job_script()
        addr = cluster.scheduler_address
    finally:
        cluster.close()
    assert "distributed.cli.dask_worker" in script and addr in script
    assert "--nthreads 1" in script and "--memory-limit 2.00GiB" in script
    if system == "slurm":
        for line in ("#SBATCH -p normal", "#SBATCH -A proj42", "#SBATCH --cpus-per-task=1", "#SBATCH --mem=2G",
                     "#SBATCH -t 04:00:00", "#SBATCH --signal=TERM@120"):
            assert line in script, (line, script)
    else:
        for line in ("#PBS -q normal", "#PBS -A proj42",
                     "#PBS -l select=1:ncpus=1:mem=2048MB", "#PBS -l walltime=04:00:00"):
            assert line in script, (line, script)


def test_an_unknown_batch_system_is_refused():
    with pytest.raises(ValueError, match="slurm or pbs"):
        _example().make_cluster("lsf")
