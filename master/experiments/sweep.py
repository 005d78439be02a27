"""Sweeps of independent co-simulations on Dask (``dask.distributed``), or serially.

More: docs/internals.md, section ``vrtcosim.experiments.sweep``.
"""
from __future__ import annotations

import asyncio
import hashlib
import importlib
import json
import logging
import os
import platform
import signal
import socket
import stat
import sys
import tempfile
import threading
import time
import traceback
import urllib.parse
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, Mapping, Optional, Sequence, Set, Union

import numpy as np

from vrtcosim.errors import VrtcosimError
from vrtcosim.files import read_input, write_bytes
from vrtcosim.units.fmu import extracted

try:  # the BLAS kernel a worker runs (OpenBLAS picks one per CPU); optional
    import threadpoolctl
except ImportError:  # pragma: no cover
    threadpoolctl = None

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
    #: run (cases run now), skipped (on disk already), duplicates (same hash as an earlier task), batches,
    #: split (batches rerun case by case), written (records appended), hashes (per task)
    stats: Dict[str, Any] = field(default_factory=dict)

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


def _private_folder(d: Path) -> bool:
    """``d`` exists (made now if missing) as a real folder of this user that no one else can write."""
    try:
        d.mkdir(mode=0o700, parents=True)
        return True
    except FileExistsError:
        pass
    except OSError:
        return False
    st = os.lstat(d)
    return stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not st.st_mode & 0o022


def _holds(p: Path, data: bytes) -> bool:
    """``p`` is a regular file holding exactly ``data``."""
    try:
        return read_input(p, what="worker FMU cache", max_bytes=len(data)) == data
    except (OSError, ValueError):
        return False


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
        d = base / f"vrtcosim_fmus_{self.token}"  # shared by this user's workers on the machine ...
        if not _private_folder(d):  # ... unless another user made it, or can write it: then one of our own
            d = Path(tempfile.mkdtemp(prefix=f"vrtcosim_fmus_{self.token}_", dir=base))

        for name, data in self.files.items():
            p = d / name
            if not _holds(p, data):  # compared by content: a file of the right size is not the right file
                write_bytes(p, data, what="worker FMU cache")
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


# --------------------------------------------------------------------------- case identity, records


#: parameters derived from the others (the planner's linear-model numbers): not part of a case's identity,
#: so a case planned on another CPU (last-bit differences) is still the same case
DERIVED_PARAMS = ("prepared",)


def _json_default(o):
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def case_hash(fn: str, params: Mapping[str, Any]) -> str:
    """SHA-256 of a case's inputs: its function and its parameters (but :data:`DERIVED_PARAMS`), canonical JSON."""
    ident = {k: v for k, v in params.items() if k not in DERIVED_PARAMS}
    text = json.dumps({"fn": fn, "params": ident}, sort_keys=True, separators=(",", ":"), default=_json_default,
                      allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


_ENV: Dict[str, Any] = {}


def worker_environment() -> Dict[str, Any]:
    """Where a case ran: host, CPU model, the BLAS library and the kernel it picked, numpy's version."""
    if _ENV:
        return dict(_ENV)
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text(errors="replace").splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    blas: Dict[str, Any] = {}
    if threadpoolctl is not None:
        try:
            for info in threadpoolctl.threadpool_info():
                if info.get("user_api") == "blas":
                    blas = {k: info.get(k) for k in ("internal_api", "version", "architecture", "prefix")}
                    break
        except Exception:  # noqa: BLE001 - diagnostics only
            blas = {}
    _ENV.update(host=socket.gethostname(), cpu=cpu, blas=blas, numpy=np.__version__,
                python=platform.python_version())
    return dict(_ENV)


class StoreError(VrtcosimError, ValueError):
    """A results file that cannot be read (named with the file and the line)."""


class CaseStore:
    """The finished cases of a sweep, one self-describing JSON record a line, appended as they complete.

    A record: ``hash`` (:func:`case_hash`), ``fn``, ``key``, ``params``, ``ok`` and ``row`` or ``error``,
    ``wall_s``/``cpu_s`` as measured where it ran, ``worker`` (:func:`worker_environment`) and ``pid``.
    A case already on disk is not written again (duplicates dropped by hash); a failed case is written
    (reported) but counts as not done, so a resume runs it again.  A last line cut short by a killed
    process is a case not finished: it is dropped when the store is opened.
    """

    NAME = "cases.jsonl"

    def __init__(self, path):
        self.path = Path(path)
        self.done: Set[str] = set()
        self.failed: Dict[str, str] = {}
        self.cpu_s = 0.0
        self.records_read = 0
        if self.path.exists():
            self._scan()

    def _scan(self):
        good = 0
        with open(self.path, "rb") as f:
            for n, line in enumerate(f, start=1):
                if not line.endswith(b"\n"):
                    break  # cut short: truncated below
                try:
                    rec = json.loads(line)
                    if not isinstance(rec.get("hash"), str):
                        raise ValueError("no hash")
                except (ValueError, AttributeError):
                    raise StoreError(f"results file '{self.path}', line {n}: not a case record") from None
                good += len(line)
                self.records_read += 1
                self._note(rec)
        if good != self.path.stat().st_size:
            with open(self.path, "r+b") as f:
                f.truncate(good)

    def _note(self, rec):
        h = rec["hash"]
        if rec.get("ok"):
            self.done.add(h)
            self.failed.pop(h, None)
            self.cpu_s += float(rec.get("cpu_s") or 0.0)
        elif h not in self.done:
            self.failed[h] = str(rec.get("error"))

    def append(self, records: Sequence[Mapping[str, Any]]) -> int:
        """Write the records not on disk yet (one write, flushed and synced); returns how many were new."""
        lines = []
        for rec in records:
            h = rec["hash"]
            if h in self.done or (not rec.get("ok") and self.failed.get(h) == str(rec.get("error"))):
                continue
            lines.append(json.dumps(rec, separators=(",", ":"), default=_json_default, allow_nan=True) + "\n")
            self._note(rec)
        if lines:
            with open(self.path, "a", encoding="utf-8") as f:
                f.write("".join(lines))
                f.flush()
                os.fsync(f.fileno())
        return len(lines)

    def records(self) -> Iterator[Dict[str, Any]]:
        """Every complete record on disk, in the order written (the last one per hash wins for a reader)."""
        if not self.path.exists():
            return
        with open(self.path, "rb") as f:
            for line in f:
                if line.endswith(b"\n"):
                    yield json.loads(line)

    def rows(self) -> Dict[str, Dict[str, Any]]:
        """hash -> row of the cases that completed."""
        return {r["hash"]: r["row"] for r in self.records() if r.get("ok")}


# --------------------------------------------------------------------------- running


class SweepError(VrtcosimError, RuntimeError):
    """A sweep that cannot go on: a scheduler that does not answer, workers that left (a one-line message)."""


class SweepInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM during a sweep: what finished is on disk (with a store)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def redact(address: Optional[str]) -> str:
    """A scheduler address fit to print: a password in it replaced by ``***``."""
    if not address:
        return ""
    try:
        u = urllib.parse.urlsplit(str(address))
        if u.password is not None:
            host = u.netloc.rsplit("@", 1)[1]
            return urllib.parse.urlunsplit(u._replace(netloc=f"{u.username}:***@{host}"))
    except ValueError:
        pass
    return str(address)


def _scrub(text: str, address: Optional[str]) -> str:
    """``text`` with the password of ``address`` (if any) blanked out."""
    try:
        pw = urllib.parse.urlsplit(str(address)).password if address else None
    except ValueError:
        pw = None
    text = text.replace(str(address), redact(address)) if address else text
    return text.replace(pw, "***") if pw else text


#: how long a sweep waits for a scheduler to connect and answer its handshake [s]
SCHEDULER_TIMEOUT_S = 30.0
#: how long a sweep waits for a worker to join a scheduler that has none (at the start or mid-sweep) [s]
WORKER_WAIT_S = 60.0
#: how often the sweep looks at the cluster while it waits for results [s]
POLL_S = 1.0
#: a batch holds cases of about this much estimated cost [s] in all (fewer when the sweep is small)
BATCH_COST_S = 30.0
#: and at most this many cases
BATCH_MAX_CASES = 256


def probe_scheduler(address: str, timeout: float = SCHEDULER_TIMEOUT_S) -> Dict[str, Any]:
    """Connect to a Dask scheduler and ask for its identity, all of it within ``timeout`` seconds.

    ``distributed.Client(address, timeout=...)`` bounds the TCP connect only: a port that accepts and
    then says nothing hangs it in the handshake, and one that answers something else can make it
    allocate what the first bytes announce.  This probe fails with one line naming the address instead.
    """
    from distributed.comm import connect

    shown = redact(address)

    async def ask():
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(ask(), timeout))
    except (asyncio.TimeoutError, TimeoutError):
        raise SweepError(f"the Dask scheduler {shown} did not answer within {timeout:g} s (connect and "
                         "handshake); is it running, and is this its address?") from None
    except (OSError, ValueError) as e:
        msg = _scrub(" ".join(str(e).split()) or type(e).__name__, address)
        raise SweepError(f"cannot reach the Dask scheduler {shown}: {msg}") from None
    except Exception as e:  # noqa: BLE001 - garbage on the port: MemoryError, decoding errors, ...
        raise SweepError(f"{shown} answered, but not as a Dask scheduler ({type(e).__name__}); is this the "
                         "scheduler's port (default 8786), not its dashboard's?") from None
    if not isinstance(reply, Mapping) or reply.get("type") != "Scheduler":
        raise SweepError(f"{shown} answered, but not as a Dask scheduler; is this the scheduler's port?")
    return dict(reply)


def local_cluster(workers: int, **kw):
    """A LocalCluster of ``workers`` single-threaded worker processes (quiet, no dashboard)."""
    from distributed import LocalCluster

    opts = dict(n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.ERROR)
    opts.update(kw)
    return LocalCluster(**opts)


def _bar(total: int, desc: str, progress: bool, initial: int = 0):
    if not progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, initial=initial, desc=desc, unit="case", file=sys.stderr, leave=False,
                mininterval=0.5, delay=0.5)


def execute_batch(items: Sequence[Sequence[Any]], fmu_dir: Optional[str] = None, token: Optional[str] = None
                  ) -> Dict[str, Any]:
    """Run a batch of cases ``[(index, fn, params), ...]`` one after the other in this process; one
    outcome per case (a raising case does not stop the others), and where they ran."""
    out = []
    for index, fn, params in items:
        r = execute(fn, params, fmu_dir, token)
        r["index"] = int(index)
        out.append(r)
    return {"cases": out, "worker": worker_environment()}


def make_batches(order: Sequence[int], costs: Sequence[float], target: float, max_cases: int = BATCH_MAX_CASES
                 ) -> List[List[int]]:
    """Consecutive runs of ``order`` (longest first) of about ``target`` cost each: cases of similar cost
    share a batch, and the batches come longest first too."""
    batches: List[List[int]] = []
    cur: List[int] = []
    acc = 0.0
    for i in order:
        c = max(0.0, float(costs[i]))
        if cur and (acc + c > target or len(cur) >= max_cases):
            batches.append(cur)
            cur, acc = [], 0.0
        cur.append(i)
        acc += c
    if cur:
        batches.append(cur)
    return batches


def batch_target(total_cost: float, workers: int) -> float:
    """Cost per batch: :data:`BATCH_COST_S`, or less so that every worker gets about eight batches."""
    n = max(1, int(workers))
    return min(BATCH_COST_S, total_cost / (8.0 * n)) if total_cost > 0 else 0.0


#: called after every batch written, with a dict (done, total, client, store): progress displays, tests'
#: fault injection.  ``VRTCOSIM_SWEEP_HOOK=module:function`` adds one from the environment.
HOOKS: List[Callable[[Dict[str, Any]], None]] = []


def _hooks() -> List[Callable[[Dict[str, Any]], None]]:
    out = list(HOOKS)
    spec = os.environ.get("VRTCOSIM_SWEEP_HOOK")
    if spec:
        out.append(resolve(spec))
    return out


class _Signals:
    """SIGINT and SIGTERM raise :class:`SweepInterrupted` in the main thread while the sweep runs."""

    def __init__(self):
        self.old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    self.old[sig] = signal.signal(sig, self._raise)
                except (ValueError, OSError):  # pragma: no cover - not settable here
                    pass
        return self

    @staticmethod
    def _raise(signum, frame):
        raise SweepInterrupted(signum)

    def __exit__(self, *exc):
        for sig, h in self.old.items():
            signal.signal(sig, h)
        return False


def run_sweep(tasks: Sequence[Task], fmu_dir=None, *, workers: int = 2, scheduler: Optional[str] = None,
              client=None, progress: bool = True, desc: str = "sweep", log: Optional[Callable[[str], None]] = None,
              store: Optional[CaseStore] = None, keep_rows: bool = True, batch_cost: Optional[float] = None,
              timeout_s: float = SCHEDULER_TIMEOUT_S, on_submitted: Optional[Callable[[], None]] = None
              ) -> SweepResult:
    """Run every task; rows in task order, failures reported with their parameters.

    ``fmu_dir``: the folder with the FMUs (shipped to the workers once each).  ``store``: a
    :class:`CaseStore`; the cases already in it are not run, the others are written to it as their
    batches complete.  ``keep_rows=False``: rows are not kept in memory (read them from the store).
    ``batch_cost``: estimated cost per Dask task (default :func:`batch_target`); a batch whose worker
    died is rerun whole by Dask, and one that killed its workers too often is split into single cases.
    SIGINT/SIGTERM end the sweep with :class:`SweepInterrupted` once the running client is closed.
    ``on_submitted()``: called once, when the first case has been handed to a worker (or starts, serially).
    """
    tasks = list(tasks)
    for i, t in enumerate(tasks):
        if not isinstance(t, Task):
            raise TypeError(f"task {i} is a {type(t).__name__}, not a Task")
        resolve(t.fn)  # a misspelt function fails here, once, not on every worker
    if workers is None or int(workers) < 0:
        raise ValueError(f"--workers {workers!r} must be >= 0 (0 = serial, no Dask)")
    t0 = time.perf_counter()
    n = len(tasks)
    rows: List[Optional[Dict[str, Any]]] = [None] * n
    walls: List[Optional[float]] = [None] * n
    pids: List[Optional[int]] = [None] * n
    cpus: List[Optional[float]] = [None] * n
    failures: List[Dict[str, Any]] = []
    hashes = [case_hash(t.fn, t.params) for t in tasks]
    first: Dict[str, int] = {}
    same: Dict[int, List[int]] = {}  # first index of a hash -> the later tasks with that hash
    for i, h in enumerate(hashes):
        if h in first:
            same[first[h]].append(i)
        else:
            first[h] = i
            same[i] = []
    on_disk = set(store.done) if store is not None else set()
    if store is not None and keep_rows and on_disk:
        for h, row in store.rows().items():
            if h in first:
                for i in [first[h]] + same[first[h]]:
                    rows[i] = row
    todo = [i for i in same if hashes[i] not in on_disk]
    order = sorted(todo, key=lambda i: (-float(tasks[i].cost), i))  # longest first
    hooks = _hooks()
    stats = {"run": 0, "skipped": n - sum(1 + len(same[i]) for i in todo), "duplicates": n - len(same),
             "batches": 0, "split": 0, "written": 0}
    client_box: List[Any] = [None]

    def record(outs: Sequence[Mapping[str, Any]], env: Optional[Mapping[str, Any]]):
        recs = []
        for out in outs:
            i = int(out["index"])
            for j in [i] + same[i]:
                walls[j], pids[j], cpus[j] = out.get("wall_s"), out.get("pid"), out.get("cpu_s")
                if out.get("ok") and keep_rows:
                    rows[j] = out["row"]
                if not out.get("ok"):
                    f = {"index": j, "key": tasks[j].label(j), "params": tasks[j].params, "error": out.get("error"),
                         "traceback": out.get("traceback")}
                    failures.append(f)
                    if log:
                        log(f"task {f['key']} failed ({_fmt_params(f['params'])}): {f['error']}")
            stats["run"] += 1
            if store is not None:
                rec = {"hash": hashes[i], "fn": tasks[i].fn, "key": tasks[i].label(i), "params": tasks[i].params,
                       "ok": bool(out.get("ok")), "wall_s": out.get("wall_s"), "cpu_s": out.get("cpu_s"),
                       "pid": out.get("pid"), "worker": dict(env or {})}
                if out.get("ok"):
                    rec["row"] = out["row"]
                else:
                    rec["error"] = out.get("error")
                recs.append(rec)
        if store is not None:
            stats["written"] += store.append(recs)
        info = {"done": stats["run"], "total": len(todo), "client": client_box[0],
                "store": str(store.path) if store is not None else None}
        for h in hooks:
            h(info)

    def finish(mode, n_workers):
        failures.sort(key=lambda f: f["index"])
        r = SweepResult(rows, failures, mode, n_workers, time.perf_counter() - t0, tasks, walls, pids, cpus)
        r.stats = dict(stats, hashes=hashes)
        return r

    fmu_arg = str(fmu_dir) if fmu_dir else None
    if client is None and scheduler is None and int(workers) == 0:
        bar = _bar(len(todo), desc, progress)
        with _Signals():
            try:
                if on_submitted is not None:
                    on_submitted()
                for i in order:
                    record([dict(execute(tasks[i].fn, tasks[i].params, fmu_arg), index=i)], worker_environment())
                    if bar is not None:
                        bar.update(1)
            finally:
                if bar is not None:
                    bar.close()
        return finish("serial", 0)

    from distributed import Client, as_completed

    cluster = None
    own_client = client is None
    shown = redact(scheduler)
    bar = None
    futs: Dict[Any, List[int]] = {}
    with _Signals():
        try:
            if client is None:
                if scheduler:
                    probe_scheduler(scheduler, timeout_s)
                    try:
                        client = Client(scheduler, timeout=timeout_s)
                    except Exception as e:  # noqa: BLE001 - named with the (redacted) address
                        raise SweepError(f"cannot connect to the Dask scheduler {shown}: "
                                         f"{_scrub(' '.join(str(e).split()), scheduler)}") from None
                    mode = "dask"
                else:
                    cluster = local_cluster(int(workers))
                    client = Client(cluster)
                    mode = "dask-local"
            else:
                mode = "dask"
            client_box[0] = client
            where = f"the Dask scheduler {shown or client.scheduler.address}"
            token = None
            if fmu_dir is not None:
                plugin = FmuCachePlugin(_fmu_files(fmu_dir))
                client.register_plugin(plugin)  # runs setup on every current and future worker
                token = plugin.token

            def n_now() -> int:
                try:
                    return len(client.nthreads(callback_timeout=timeout_s))
                except Exception as e:  # noqa: BLE001 - the scheduler went away
                    raise SweepError(f"{where} stopped answering ({type(e).__name__}); "
                                     + _progress_note(stats, len(todo), store)) from None

            n_workers = n_now()
            if n_workers == 0:  # an external scheduler with no workers would otherwise wait forever
                try:
                    client.wait_for_workers(1, timeout=WORKER_WAIT_S)
                except Exception:  # noqa: BLE001 - distributed raises TimeoutError (its own or asyncio's)
                    raise SweepError(f"{where} has no workers (waited {WORKER_WAIT_S:.0f} s)") from None
                n_workers = n_now()
            total = sum(max(0.0, float(tasks[i].cost)) for i in order)
            target = batch_cost if batch_cost is not None else batch_target(total, n_workers)
            batches = make_batches(order, [t.cost for t in tasks], target)
            stats["batches"] = len(batches)
            run_id = uuid.uuid4().hex[:8]

            def submit(batch: List[int], tag: str):
                items = [(i, tasks[i].fn, tasks[i].params) for i in batch]
                key = f"{desc}-{run_id}-{tag}-{tasks[batch[0]].label(batch[0])}"
                f = client.submit(execute_batch, items, fmu_arg, token, key=key,
                                  priority=float(max(tasks[i].cost for i in batch)), pure=False)
                futs[f] = batch
                return f

            for b, batch in enumerate(batches):
                submit(batch, f"b{b}")
                if b == 0 and on_submitted is not None:
                    on_submitted()
            bar = _bar(len(todo), desc, progress)
            ac = as_completed(list(futs))
            no_workers_since = None
            last_look = time.monotonic()
            while not ac.is_empty():
                done = ac.next_batch(block=False)
                if not done:
                    time.sleep(0.02)  # short naps: a signal or a lost cluster is noticed within POLL_S
                for f in done:
                    batch = futs.pop(f)
                    try:
                        out = f.result()
                    except BaseException as e:  # noqa: BLE001 - e.g. KilledWorker: the worker died under it
                        if isinstance(e, KeyboardInterrupt):
                            raise
                        if len(batch) > 1:  # a case in it may be the culprit: one by one, so only it fails
                            stats["split"] += 1
                            for i in batch:
                                ac.add(submit([i], f"s{i}"))
                            f.release()
                            continue
                        err = f"{type(e).__name__}: {' '.join(str(e).split())}"
                        out = {"cases": [{"index": batch[0], "ok": False, "error": err}], "worker": {}}
                    record(out["cases"], out.get("worker"))
                    if bar is not None:
                        bar.update(len(out["cases"]))
                    f.release()
                if futs and time.monotonic() - last_look >= POLL_S:
                    last_look = time.monotonic()
                    if n_now() == 0:
                        no_workers_since = no_workers_since or time.monotonic()
                        if time.monotonic() - no_workers_since > WORKER_WAIT_S:
                            raise SweepError(f"every worker of {where} left mid-sweep (none for "
                                             f"{WORKER_WAIT_S:.0f} s); " + _progress_note(stats, len(todo), store))
                    else:
                        no_workers_since = None
        except BaseException:
            if client is not None and futs:
                try:
                    client.cancel(list(futs))
                except Exception as e:  # noqa: BLE001 - closing anyway; the sweep's own error is raised
                    print(f"vrtcosim: could not cancel the {len(futs)} pending tasks: {e}", file=sys.stderr)
            raise
        finally:
            if bar is not None:
                bar.close()
            if own_client and client is not None:
                try:
                    client.close(timeout=10)
                except Exception as e:  # noqa: BLE001 - reported, the sweep's outcome stands
                    print(f"sweep: closing the Dask client: {type(e).__name__}: {e}", file=sys.stderr)
                if cluster is not None:
                    try:
                        cluster.close(timeout=10)
                    except Exception as e:  # noqa: BLE001
                        print(f"sweep: closing the local cluster: {type(e).__name__}: {e}", file=sys.stderr)
    return finish(mode, n_workers)


def _progress_note(stats: Mapping[str, Any], total: int, store: Optional[CaseStore]) -> str:
    where = f"on disk in '{store.path}'" if store is not None else "in memory only (no results folder)"
    return f"{stats['run']} of {total} cases finished, {where}"


__all__ = ["Task", "SweepResult", "run_sweep", "execute", "execute_batch", "resolve", "FmuCachePlugin",
           "local_cluster", "STATS", "worker_info", "failing_task", "CaseStore", "StoreError", "case_hash",
           "worker_environment", "SweepError", "SweepInterrupted", "redact", "probe_scheduler", "make_batches",
           "batch_target", "HOOKS", "DERIVED_PARAMS"]
