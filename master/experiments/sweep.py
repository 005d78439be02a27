"""Sweeps of independent co-simulations on Dask (``dask.distributed``), or serially.

More: docs/internals.md, section ``vrtcosim.experiments.sweep``.
"""
from __future__ import annotations

import hashlib
import importlib
import logging
import os
import sys
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Union

from vrtcosim.units.fmu import extracted

#: plugin token -> folder holding this worker's copy of the FMUs (filled by FmuCachePlugin.setup)
_WORKER_FMUS: Dict[str, str] = {}
#: per-process counters (tests read them through a task): FMU files extracted by the plugin, tasks run
STATS: Dict[str, int] = {"fmus_extracted": 0, "tasks": 0, "plugin_setups": 0}


@dataclass
class Task:
    """One independent co-simulation: ``fn(params, fmu_dir) -> dict``."""

    fn: str  # "package.module:function"
    params: Dict[str, Any] = field(default_factory=dict)
    cost: float = 1.0  # expected cost (the scheduler runs the largest first)
    key: Optional[str] = None  # label for messages (default: fn name and index)

    def label(self, index: int) -> str:
        return self.key or f"{self.fn.rsplit(':', 1)[-1]}-{index}"


@dataclass
class SweepResult:
    rows: List[Optional[Dict[str, Any]]]
    failures: List[Dict[str, Any]]
    mode: str  # "serial" | "dask-local" | "dask"
    workers: int
    wall_s: float
    tasks: List[Task] = field(default_factory=list)
    task_wall_s: List[Optional[float]] = field(default_factory=list)  # per task, as measured where it ran
    task_pid: List[Optional[int]] = field(default_factory=list)  # the process that ran it
    task_cpu_s: List[Optional[float]] = field(default_factory=list)  # CPU time of the process in the task

    @property
    def ok(self) -> List[Dict[str, Any]]:
        """The rows of the tasks that completed, in task order."""
        return [r for r in self.rows if r is not None]

    def failure_lines(self) -> List[str]:
        return [f"task {f['key']} failed ({_fmt_params(f['params'])}): {f['error']}" for f in self.failures]


def _fmt_params(p: Mapping[str, Any]) -> str:
    items = []
    for k, v in p.items():
        if isinstance(v, Mapping):
            continue  # nested settings: too long for a line
        items.append(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}")
    return ", ".join(items)


def resolve(fn: Union[str, Callable]) -> Callable:
    """``"module:function"`` -> the function (imported here, i.e. on the worker)."""
    if callable(fn):
        return fn
    mod, _, name = str(fn).partition(":")
    if not mod or not name:
        raise ValueError(f"task function {fn!r} must be 'module:function'")
    obj = importlib.import_module(mod)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def execute(fn: str, params: Dict[str, Any], fmu_dir: Optional[str] = None, token: Optional[str] = None
            ) -> Dict[str, Any]:
    """Run one task (in any process): ``{"ok": True, "row": ...}`` or ``{"ok": False, "error": ...}``.

    ``token``: the FMU plugin's token; on a worker that ran the plugin, the
    task gets the worker's local FMU folder instead of ``fmu_dir``.
    """
    STATS["tasks"] += 1
    d = _WORKER_FMUS.get(token) if token else None
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        row = resolve(fn)(params, d or fmu_dir)
        return {"ok": True, "row": row, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                "pid": os.getpid()}
    except BaseException as e:  # noqa: BLE001 - reported with the task's parameters
        if isinstance(e, KeyboardInterrupt):
            raise
        msg = " ".join((str(e).strip() or type(e).__name__).split())
        return {"ok": False, "error": f"{type(e).__name__}: {msg}", "traceback": traceback.format_exc(),
                "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "pid": os.getpid()}


# --------------------------------------------------------------------------- FMUs on the workers


def _fmu_files(fmu_dir) -> Dict[str, bytes]:
    d = Path(fmu_dir)
    if not d.is_dir():
        raise FileNotFoundError(f"FMU folder '{d}' not found (build the FMUs: vrtcosim build --out {d})")
    files = {p.name: p.read_bytes() for p in sorted(d.glob("*.fmu"))}
    if not files:
        raise FileNotFoundError(f"no .fmu files in '{d}' (build them: vrtcosim build --out {d})")
    return files


try:  # distributed is a declared dependency; the serial mode works without it
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPluginBase
except ImportError:  # pragma: no cover
    _WorkerPluginBase = object


class FmuCachePlugin(_WorkerPluginBase):
    """Ship the FMU files to each worker once, extract each once, record the folder in :data:`_WORKER_FMUS`."""

    def __init__(self, files: Dict[str, bytes]):
        self.files = dict(files)
        h = hashlib.sha256()
        for name in sorted(self.files):
            h.update(name.encode())
            h.update(hashlib.sha256(self.files[name]).digest())
        self.token = h.hexdigest()[:16]
        self.name = f"vrtcosim-fmus-{self.token}"

    def setup(self, worker=None):
        if self.token in _WORKER_FMUS and Path(_WORKER_FMUS[self.token]).is_dir():
            return  # registered again (another sweep on the same cluster): already here
        base = Path(getattr(worker, "local_directory", None) or os.environ.get("TMPDIR", "/tmp"))
        d = base / f"vrtcosim_fmus_{self.token}"
        d.mkdir(parents=True, exist_ok=True)

        for name, data in self.files.items():
            p = d / name
            if not p.exists() or p.stat().st_size != len(data):
                tmp = p.with_suffix(".part")
                tmp.write_bytes(data)
                os.replace(tmp, p)
            extracted(p)  # once per worker process (cached by SHA-256 afterwards)
            STATS["fmus_extracted"] += 1
        STATS["plugin_setups"] += 1
        _WORKER_FMUS[self.token] = str(d)


def worker_info(params: Dict[str, Any], fmu_dir) -> Dict[str, Any]:
    """A task reporting where it ran (tests): pid, this process's counters and its FMU folder."""
    if params.get("sleep"):
        time.sleep(float(params["sleep"]))
    return {"pid": os.getpid(), "fmu_dir": str(fmu_dir), "stats": dict(STATS), "value": params.get("value")}


def failing_task(params: Dict[str, Any], fmu_dir) -> Dict[str, Any]:
    """A task that fails when ``params['fail']`` is true, or kills its process when ``params['crash']`` is
    (tests, and a demonstration of the reporting)."""
    if params.get("crash"):
        os._exit(3)  # like an FMU crashing the worker process
    if params.get("fail"):
        raise ValueError(f"deliberate failure for case {params.get('value')!r}")
    return {"value": params.get("value"), "square": float(params.get("value", 0)) ** 2}


# --------------------------------------------------------------------------- running


def local_cluster(workers: int, **kw):
    """A LocalCluster of ``workers`` single-threaded worker processes (quiet, no dashboard)."""
    from distributed import LocalCluster

    opts = dict(n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.ERROR)
    opts.update(kw)
    return LocalCluster(**opts)


def _bar(total: int, desc: str, progress: bool):
    if not progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, desc=desc, unit="case", file=sys.stderr, leave=False, mininterval=0.5, delay=0.5)


#: how long a sweep waits for a worker to join a scheduler that has none [s]
WORKER_WAIT_S = 60.0


def run_sweep(tasks: Sequence[Task], fmu_dir=None, *, workers: int = 2, scheduler: Optional[str] = None,
              client=None, progress: bool = True, desc: str = "sweep", log: Optional[Callable[[str], None]] = None
              ) -> SweepResult:
    """Run every task; rows in task order, failures reported with their parameters.

    ``fmu_dir``: the folder with the FMUs (shipped to the workers once each).
    """
    tasks = list(tasks)
    for i, t in enumerate(tasks):
        if not isinstance(t, Task):
            raise TypeError(f"task {i} is a {type(t).__name__}, not a Task")
        resolve(t.fn)  # a misspelt function fails here, once, not on every worker
    if workers is None or int(workers) < 0:
        raise ValueError(f"--workers {workers!r} must be >= 0 (0 = serial, no Dask)")
    t0 = time.perf_counter()
    rows: List[Optional[Dict[str, Any]]] = [None] * len(tasks)
    walls: List[Optional[float]] = [None] * len(tasks)
    pids: List[Optional[int]] = [None] * len(tasks)
    cpus: List[Optional[float]] = [None] * len(tasks)
    failures: List[Dict[str, Any]] = []
    order = sorted(range(len(tasks)), key=lambda i: (-float(tasks[i].cost), i))  # longest first

    def record(i, out):
        walls[i], pids[i], cpus[i] = out.get("wall_s"), out.get("pid"), out.get("cpu_s")
        if out.get("ok"):
            rows[i] = out["row"]
        else:
            f = {"index": i, "key": tasks[i].label(i), "params": tasks[i].params, "error": out.get("error"),
                 "traceback": out.get("traceback")}
            failures.append(f)
            if log:
                log(f"task {f['key']} failed ({_fmt_params(f['params'])}): {f['error']}")

    if client is None and scheduler is None and int(workers) == 0:
        bar = _bar(len(tasks), desc, progress)
        for i in order:
            record(i, execute(tasks[i].fn, tasks[i].params, str(fmu_dir) if fmu_dir else None))
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        failures.sort(key=lambda f: f["index"])
        return SweepResult(rows, failures, "serial", 0, time.perf_counter() - t0, tasks, walls, pids, cpus)

    from distributed import Client, as_completed

    cluster = None
    own_client = client is None
    if client is None:
        if scheduler:
            client = Client(scheduler)
            mode = "dask"
        else:
            cluster = local_cluster(int(workers))
            client = Client(cluster)
            mode = "dask-local"
    else:
        mode = "dask"
    try:
        token = None
        if fmu_dir is not None:
            plugin = FmuCachePlugin(_fmu_files(fmu_dir))
            client.register_plugin(plugin)  # runs setup on every current and future worker
            token = plugin.token
        n_workers = len(client.scheduler_info().get("workers", {}))
        if n_workers == 0:  # an external scheduler with no workers would otherwise wait forever
            try:
                client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except Exception:  # noqa: BLE001 - distributed raises TimeoutError (its own or asyncio's)
                raise RuntimeError(f"the Dask scheduler {scheduler or ''} has no workers "
                                   f"(waited {WORKER_WAIT_S:.0f} s)".replace("  ", " ")) from None
            n_workers = len(client.scheduler_info().get("workers", {}))
        futs = {}
        bar = None
        run_id = uuid.uuid4().hex[:8]
        for i in order:
            t = tasks[i]
            f = client.submit(execute, t.fn, t.params, str(fmu_dir) if fmu_dir else None, token,
                              key=f"{desc}-{run_id}-{i}-{t.label(i)}", priority=float(t.cost),
                              pure=False)
            futs[f] = i
        bar = _bar(len(tasks), desc, progress)
        for f in as_completed(list(futs)):
            i = futs[f]
            try:
                out = f.result()
            except BaseException as e:  # noqa: BLE001 - e.g. KilledWorker: the worker died under the task
                if isinstance(e, KeyboardInterrupt):
                    raise
                out = {"ok": False, "error": f"{type(e).__name__}: {' '.join(str(e).split())}"}
            record(i, out)
            if bar is not None:
                bar.update(1)
            f.release()
    finally:
        if bar is not None:
            bar.close()
        if own_client:
            client.close()
            if cluster is not None:
                cluster.close()
    failures.sort(key=lambda f: f["index"])
    return SweepResult(rows, failures, mode, n_workers, time.perf_counter() - t0, tasks, walls, pids, cpus)


__all__ = ["Task", "SweepResult", "run_sweep", "execute", "resolve", "FmuCachePlugin", "local_cluster", "STATS",
           "worker_info", "failing_task"]
