"""Where ``a2data build`` runs its shard tasks: a local process pool that survives its
workers, or Ray.

An executor knows nothing of builds: the caller passes in ``run(task, config, out,
progress)``, the function that does one task and returns its result (never raising; a
result names its task as ``result.task``), and the callbacks that take results and
progress. ``run`` must be a module-level function: workers and Ray get it by its
importable name, and the pool imports its module before the workers start.

Local pool (workers started by :func:`start_method`, one job = the shards of one scene or one shard):

- A worker reports each job's start (its pid) and each finished shard through a queue,
  so the shards a job finished are kept even if its process dies later.
- A worker that dies (``kill -9``, the OOM killer, a segfault) breaks the pool: the pool
  is started again and the unfinished jobs are resubmitted. The job that was running in
  the dead process is retried once; if it dies again, its remaining shards are reported
  failed with the signal and the build goes on.
- Workers ignore Ctrl-C (the main process decides) and exit by themselves when the main
  process is gone (their parent, the fork server, exits with it).
- ``KeyboardInterrupt`` in the main process (the first Ctrl-C) cancels what is queued and
  stops the workers at once; finished shards are already reported.

Ray: a cluster address gets ``BuildConfig.ray_timeout_s`` to answer a probe before the build connects.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import signal
import sys
import threading
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .errors import InputError

MAX_JOB_ATTEMPTS = 2
"""Tries of a job whose worker process died (the first run and one retry)."""
PARENT_POLL_S = 0.5
"""How often (s) a worker checks that the main process still lives."""
WAIT_S = 0.25
"""How often (s) the main process collects progress while jobs run."""

_QUEUE = None  # message queue of the pool, set in each worker


# --------------------------------------------------------------------------------------
# Worker side
# --------------------------------------------------------------------------------------


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, killed but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _watch_main(main_pid: int) -> None:
    """Exit this worker as soon as the main process is gone: a SIGKILLed build leaves no
    workers behind (and the fork server, which lives while its children do, exits then too)."""
    while True:
        time.sleep(PARENT_POLL_S)
        if not _alive(main_pid):
            os._exit(1)


def _init_worker(queue, main_pid: int) -> None:
    import cv2

    # Workers say nothing themselves: every error comes back as a task result. A worker
    # the pool ends while it starts (after another one died) would otherwise print a
    # traceback of the closed pipe it was reading.
    sys.stderr = open(os.devnull, "w")
    global _QUEUE
    _QUEUE = queue
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle
    cv2.setNumThreads(1)  # one core per worker: the pool is the parallelism
    threading.Thread(target=_watch_main, args=(main_pid,), daemon=True, name="main-watch").start()


def _pool_job(run: Callable, job_id: int, tasks: list, config, out: Path) -> list:
    """Tasks of one job in a pool worker; every result is also sent as soon as it exists."""
    queue = _QUEUE
    queue.put(("start", job_id, os.getpid()))
    results = []
    for task in tasks:
        result = run(task, config, out, lambda n: queue.put(("progress", n)))
        queue.put(("result", job_id, result))
        results.append(result)
    return results


# --------------------------------------------------------------------------------------
# Main side
# --------------------------------------------------------------------------------------


def _signal_name(exitcode: int | None) -> str:
    if exitcode is None:
        return "unknown cause"
    if exitcode < 0:
        try:
            return f"signal {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"signal {-exitcode}"
    return f"exit code {exitcode}"


@dataclass
class _Job:
    tasks: list
    attempts: int = 0
    pid: int | None = None
    done: set = field(default_factory=set)
    """Keys of the tasks whose results came back."""

    def remaining(self, key) -> list:
        return [t for t in self.tasks if key(t) not in self.done]


PRELOAD = ("a2data.pursuit", "a2data.shade", "a2data.pngrows", "a2data.hitrefine", "scipy.ndimage")
"""Modules imported once before the workers start (in the fork server, or in this process
before it forks), after the module of the task function: a worker imports scipy.ndimage
on its first scene otherwise, and the compiled path, expert, shading and PNG-filter
loops (numba and their cached machine code, ~0.5 CPU-s; :mod:`a2data.pursuit` imports
:mod:`a2data.lineofsight`) on its first path and goal view. A build of generated houses
needs neither trimesh (the furniture primitives are stored, cross-sections are
:mod:`a2data.sections`) nor pandas (shards and meta tables are built by
:mod:`a2data.arrow`); a mesh scene's worker imports trimesh to load it, in parallel with
the other workers."""


def _preload(run: Callable | None = None) -> list[str]:
    """The module of ``run``, then :data:`PRELOAD`, less the modules not installed."""
    names = ((run.__module__,) if run is not None else ()) + PRELOAD
    return [name for name in names if importlib.util.find_spec(name) is not None]


def preload(run: Callable | None = None) -> None:
    """Import the module of ``run`` and :data:`PRELOAD` in this process (what a pool imports
    before its workers fork)."""
    for name in _preload(run):
        importlib.import_module(name)


def start_method() -> str:
    """How pool workers start: ``fork`` on Linux while this process has made no Embree scene
    (the ``a2data build`` command: workers start at once, with everything imported), else
    ``forkserver`` (workers fork from a clean server that imports a2data once, about a
    CPU-second before the first one runs). Embree's TBB threads do not survive a fork: a
    child of a process that used them could hang building its own scenes.

    OpenCV's threads do not survive one either (a child of a process whose OpenCV pool ran
    could hang in its first ``cv2.setNumThreads``), but that pool can be stopped and
    started again: a forking pool runs with it stopped (:func:`opencv_pool_stopped`)."""
    from .raycast import embree_started

    return "fork" if sys.platform.startswith("linux") and not embree_started() else "forkserver"


@contextmanager
def opencv_pool_stopped():
    """Within the block this process's OpenCV runs on one thread, so it has no pool threads
    a forked child would inherit half of; its thread count is set back after. A no-op while
    OpenCV is not imported (nothing can have started its pool)."""
    cv2 = sys.modules.get("cv2")
    if cv2 is None:
        yield
        return
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # joins the pool's threads (OpenCV starts them again on demand)
    try:
        yield
    finally:
        cv2.setNumThreads(threads)


class _Pool:
    """One ``ProcessPoolExecutor`` and its queue, running ``run`` on its tasks; started again
    after a break."""

    def __init__(self, workers: int, run: Callable):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context(start_method())
        self._opencv = ExitStack()
        if ctx.get_start_method() == "forkserver":
            ctx.set_forkserver_preload(_preload(run))
        else:
            preload(run)  # once here, before the fork, not once per worker
        self.run = run
        self.queue = ctx.Queue()
        self.executor = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                            initargs=(self.queue, os.getpid()))
        self.processes: dict = {}
        if ctx.get_start_method() == "fork":
            # the workers fork at the first submit; this process runs no OpenCV until stop()
            self._opencv.enter_context(opencv_pool_stopped())

    def submit(self, job_id: int, tasks: list, config, out: Path):
        from concurrent.futures import Future
        from concurrent.futures.process import BrokenProcessPool

        try:
            future = self.executor.submit(_pool_job, self.run, job_id, tasks, config, out)
        except BrokenProcessPool as error:  # a worker died already (forked ones start at once)
            future = Future()
            future.set_exception(error)
        self.processes.update(getattr(self.executor, "_processes", None) or {})
        return future

    def messages(self) -> list:
        out = []
        while True:
            try:
                out.append(self.queue.get_nowait())
            except Exception:  # queue.Empty, or a queue a dying worker left unreadable
                return out

    def exitcode(self, pid: int | None, wait_s: float = 2.0) -> int | None:
        process = self.processes.get(pid)
        if process is None:
            return None
        process.join(wait_s)
        return process.exitcode

    def stop(self) -> None:
        """Cancel queued jobs and end the workers now (no waiting for running jobs)."""
        self.processes.update(getattr(self.executor, "_processes", None) or {})
        self.executor.shutdown(wait=False, cancel_futures=True)
        for process in list(self.processes.values()):
            if process.is_alive():
                process.terminate()
        for process in list(self.processes.values()):
            process.join(5.0)
        self.queue.close()
        self.queue.cancel_join_thread()
        self._opencv.close()


def run_local(run: Callable, jobs: list[list], config, out: Path, on_progress: Callable[[int], None],
              on_result: Callable, key: Callable, failed: Callable, stopping: Callable[[], bool] = lambda: False) -> None:
    """Run ``jobs`` (lists of tasks) on ``config.num_workers`` processes, each task as
    ``run(task, config, out, progress)``.

    ``on_progress(n)`` gets what the tasks' ``progress`` calls tell, as they run;
    ``on_result(result)`` gets every task result once; ``key(task)`` identifies a task;
    ``failed(task, message)`` makes the result of a task that could not run; when
    ``stopping()`` turns true no further job is started and queued ones are dropped.
    """
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    todo = {i: _Job(list(tasks)) for i, tasks in enumerate(jobs)}
    restarts = 0

    def take(messages) -> None:
        for message in messages:
            if message[0] == "progress":
                on_progress(message[1])
            elif message[0] == "start":
                todo[message[1]].pid = message[2]
            elif message[0] == "result" and key(message[2].task) not in todo[message[1]].done:
                todo[message[1]].done.add(key(message[2].task))
                on_result(message[2])

    pool = _Pool(config.num_workers, run)
    try:
        futures = {pool.submit(i, job.tasks, config, out): i for i, job in todo.items()}

        while futures:
            done, _ = wait(futures, timeout=WAIT_S, return_when=FIRST_COMPLETED)
            take(pool.messages())
            if stopping():
                return
            broken = []
            for future in done:
                job_id = futures.pop(future)
                job = todo[job_id]
                try:
                    results = future.result()
                except BrokenProcessPool:
                    broken.append(job_id)
                    continue
                except Exception as error:  # the job itself could not run (a bug): its shards fail
                    results = [failed(t, f"worker job failed: {type(error).__name__}: {error}") for t in job.remaining(key)]
                for result in results:
                    if key(result.task) not in job.done:
                        job.done.add(key(result.task))
                        on_result(result)
            if not broken:
                continue
            # The pool is broken: every unfinished job comes back here. Find the one
            # whose process died, charge it a try, start a new pool, resubmit.
            broken += [futures.pop(f) for f in list(futures)]
            time.sleep(WAIT_S)
            take(pool.messages())
            dead = {}
            for job_id in broken:
                code = pool.exitcode(todo[job_id].pid, wait_s=0.5)
                if code is not None and code != -signal.SIGTERM:
                    dead[job_id] = code
            causes = [p.exitcode for p in pool.processes.values() if p.exitcode not in (None, 0, -signal.SIGTERM)]
            pool.stop()
            restarts += 1
            if restarts > 2 * len(jobs) + 2:  # processes die whatever runs: give up on the rest
                dead = {job_id: dead.get(job_id, causes[0] if causes else None) for job_id in broken}
            for job_id in broken:
                job = todo[job_id]
                if job_id in dead:
                    job.attempts += 1
                    if job.attempts >= MAX_JOB_ATTEMPTS or restarts > 2 * len(jobs) + 2:
                        message = f"worker process died ({_signal_name(dead[job_id])}) {job.attempts} time(s) running this shard"
                        for task in job.remaining(key):
                            job.done.add(key(task))
                            on_result(failed(task, message))
            pool = _Pool(config.num_workers, run)
            for job_id in broken:
                job = todo[job_id]
                if job.remaining(key):
                    job.pid = None
                    futures[pool.submit(job_id, job.remaining(key), config, out)] = job_id
    finally:
        take(pool.messages())  # shards finished before a stop or an interrupt are kept
        pool.stop()


def _counted(run: Callable, task, config, out: Path) -> tuple:
    """``run``'s result for ``task`` and the sum of what it told its ``progress`` (a Ray task
    cannot call back the main process while it runs)."""
    told = [0]

    def progress(n: int) -> None:
        told[0] += n

    result = run(task, config, out, progress)
    return result, told[0]


def run_ray(run: Callable, tasks: list, config, out: Path, on_progress, on_result,
            stopping: Callable[[], bool] = lambda: False) -> None:
    """Run ``tasks`` as Ray tasks (one CPU each) on a local Ray or the cluster at
    ``config.ray_address``, each as ``run(task, config, out, progress)``; ``on_progress``
    hears a task's progress when its result comes back."""
    try:
        import ray
    except ImportError:
        raise InputError('--executor ray needs Ray: pip install "a2nav-toolkit[ray]"') from None

    started_here = not ray.is_initialized()
    if started_here:
        _ray_init(ray, config)
    try:
        remote = ray.remote(num_cpus=1)(_counted)
        config_ref = ray.put(config)
        pending = [remote.remote(run, task, config_ref, out) for task in tasks]
        while pending:
            if stopping():
                for ref in pending:
                    ray.cancel(ref, force=True)
                return
            done, pending = ray.wait(pending, num_returns=1, timeout=0.5)
            for ref in done:
                result, told = ray.get(ref)
                on_progress(told)
                on_result(result)
    finally:
        if started_here:
            ray.shutdown()


RAY_PROBE = "import sys, ray; ray.init(address=sys.argv[1], log_to_driver=False); ray.shutdown()"
"""Run in a child process before the build connects: a cluster that never answers costs that
child, not a hung build (``ray.init`` blocks in native code, out of reach of timers)."""


def _ray_init(ray, config) -> None:
    if config.ray_address:
        ray.init(address=config.ray_address, log_to_driver=False)
    else:
        ray.init(num_cpus=config.num_workers, log_to_driver=False, include_dashboard=False)


def probe_ray(config) -> None:
    """With ``--executor ray --ray-address A``: check that the cluster answers within
    ``config.ray_timeout_s``, so an address that never answers is a clear error, not a hang."""
    if config.executor != "ray" or not config.ray_address:
        return
    import subprocess
    import sys

    where = f"--ray-address {config.ray_address}"
    try:
        probe = subprocess.run([sys.executable, "-c", RAY_PROBE, config.ray_address], capture_output=True, text=True,
                               timeout=config.ray_timeout_s)
    except subprocess.TimeoutExpired:
        raise InputError(f"{where}: no answer within {config.ray_timeout_s:g} s (--ray-timeout); "
                         f"check the address and that the cluster is up (`ray status`)") from None
    if probe.returncode != 0:
        lines = [line for line in probe.stderr.strip().splitlines() if line.strip()]
        raise InputError(f"{where}: cannot connect ({(lines[-1] if lines else f'exit code {probe.returncode}')[:300]})")
