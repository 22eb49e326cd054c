"""Running a command over many scenes: in this process, in ``--workers N`` local processes, or
as Ray tasks (``--ray [ADDRESS]``), one task per scene. Workers write their own results; frame
events (done, failed, and the metrics payload of ``eval``) come back to the process that started
the run, which draws the progress bar and pools the metrics."""

from __future__ import annotations

import os
import signal
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from . import commands

FrameEvent = Callable[[str, str, "str | None", Any], None]  # scene path, key, error, payload


@dataclass
class Task:
    path: str
    keys: list[str]


@dataclass
class SceneOutcome:
    path: str
    error: str | None = None  # the scene failed as a whole (nothing of it was written)


@dataclass
class RunResult:
    outcomes: list[SceneOutcome] = field(default_factory=list)
    interrupted: bool = False


def _scene_error(e: BaseException) -> str:
    if isinstance(e, (OSError, RuntimeError, ValueError, TypeError, KeyError)):
        return f"{type(e).__name__}: {e}"
    return "".join(traceback.format_exception_only(type(e), e)).strip()


def scene_events(command: str, options: dict, task: Task):
    """Runs one scene task here, yielding ``("frame", path, key, error, payload)`` per frame
    and ``("scene", path, error)`` last (error None: the scene's outputs are in place). Only
    KeyboardInterrupt and SystemExit escape."""
    cmd = commands.make(command, options)
    try:
        for key, err, payload in cmd.process_scene(task.path, task.keys):
            yield ("frame", task.path, key, err, payload)
    except Exception as e:  # noqa: BLE001 - any failure of one scene is reported
        yield ("scene", task.path, _scene_error(e))
        return
    yield ("scene", task.path, None)


def execute(command: str, options: dict, task: Task, on_frame: FrameEvent) -> SceneOutcome:
    """scene_events() with the frame events passed to ``on_frame``; an exception of
    ``on_frame`` (the main process is gone: a broken pipe) closes the scene's generator, which
    drops its temporary copy, and propagates."""
    events = scene_events(command, options, task)
    try:
        for ev in events:
            if ev[0] == "frame":
                on_frame(*ev[1:])
            else:
                return SceneOutcome(ev[1], ev[2])
    finally:
        events.close()
    raise AssertionError("unreachable")


def run_serial(command, options, tasks, on_frame, on_outcome) -> RunResult:
    res = RunResult()
    try:
        for t in tasks:
            out = execute(command, options, t, on_frame)
            res.outcomes.append(out)
            on_outcome(out)
    except KeyboardInterrupt:
        res.interrupted = True
    return res


# --- local processes ---------------------------------------------------------------------


class _Terminate(BaseException):
    pass


def _on_sigterm(signum, frame):
    raise _Terminate()


def _worker_main(conn, command: str, options: dict) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)  # blocked by the parent
        while True:
            msg = conn.recv()
            if msg is None:
                return
            task = Task(*msg)

            def on_frame(path, key, err, payload):
                conn.send(("frame", path, key, err, payload))

            out = execute(command, options, task, on_frame)
            conn.send(("scene", out.path, out.error))
    except (_Terminate, EOFError, OSError, KeyboardInterrupt):  # OSError: a broken pipe
        return


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


class _Worker:
    def __init__(self, ctx, command, options):
        self.conn, child = ctx.Pipe(duplex=True)
        # Started with SIGINT ignored (kept across exec): Ctrl-C reaches only this process,
        # which stops the workers in order. (Signal handlers can be set in the main thread only.)
        # SIGINT and SIGTERM are held back while the worker starts: stopped half-way, the new
        # process would find its start-up data cut off and print a traceback.
        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        try:
            self.proc = ctx.Process(
                target=_worker_main, args=(child, command, options), daemon=True
            )
            self.proc.start()
        finally:
            if main:
                signal.signal(signal.SIGINT, old)
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        child.close()
        self.task: Task | None = None


def _describe_exit(code) -> str:
    if code is None:
        return "is gone"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code}"


def run_processes(command, options, tasks, on_frame, on_outcome, workers: int) -> RunResult:
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    res = RunResult()
    queue = deque(tasks)
    pool: list[_Worker] = []

    def finish(w: _Worker, error: str | None):
        out = SceneOutcome(w.task.path, error)
        w.task = None
        res.outcomes.append(out)
        on_outcome(out)

    try:
        while len(pool) < min(workers, len(tasks)):
            pool.append(_Worker(ctx, command, options))
        while True:
            for w in pool:
                if w.task is None and queue:
                    w.task = queue.popleft()
                    w.conn.send((w.task.path, w.task.keys))
            busy = [w for w in pool if w.task is not None]
            if not busy:
                break
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=0.5)
            for w in busy:
                dead = w.proc.sentinel in ready
                while w.task is not None and (w.conn in ready or dead):
                    try:
                        if not w.conn.poll():
                            break
                        msg = w.conn.recv()
                    except (EOFError, OSError):
                        break
                    if msg[0] == "frame":
                        on_frame(*msg[1:])
                    else:
                        finish(w, msg[2])
                if dead or not w.proc.is_alive():
                    w.proc.join()
                    if w.task is not None:
                        finish(
                            w,
                            f"worker process {w.proc.pid} {_describe_exit(w.proc.exitcode)}"
                            " while working on this scene; nothing of it was written",
                        )
                    pool[pool.index(w)] = _Worker(ctx, command, options)
    except KeyboardInterrupt:
        res.interrupted = True
    finally:
        for w in pool:
            try:
                w.conn.send(None)
            except (OSError, ValueError):
                pass
            if w.task is not None and w.proc.is_alive():
                w.proc.terminate()  # SIGTERM: the worker drops its temporary copy and exits
        for w in pool:
            w.proc.join(timeout=30)
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()
            w.conn.close()
    return res


# --- Ray -----------------------------------------------------------------------------------


def _ray_scene(command: str, options: dict, path: str, keys: list[str]):
    """A Ray streaming-generator task: the scene_events() of one scene."""
    yield from scene_events(command, options, Task(path, keys))


def check_ray_cpus(ray, cpus_per_task: int) -> None:
    """Fails fast where no node of the cluster can ever give a task ``cpus_per_task`` CPUs
    (Ray would wait for them forever)."""
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    per_node = [float(n.get("Resources", {}).get("CPU", 0)) for n in nodes]
    largest = max(per_node, default=0.0)
    if cpus_per_task > largest:
        total = sum(per_node)
        raise RuntimeError(
            f"--threads {cpus_per_task}: each Ray task asks for {cpus_per_task} CPUs, but the "
            f"largest node of the cluster offers {largest:g} ({len(nodes)} nodes, {total:g} "
            f"CPUs in all); give --threads {max(1, int(largest))} or less"
        )


def run_ray(
    command,
    options,
    tasks,
    on_frame,
    on_outcome,
    address: str | None,
    cpus_per_task: int,
    local_cpus: int | None,
    quiet: bool,
) -> RunResult:
    try:
        import ray
    except ImportError as e:
        raise RuntimeError("--ray needs Ray: pip install 'rvloss[ray]'") from e
    import logging

    started = False
    if not ray.is_initialized():
        kw: dict = {
            "include_dashboard": False,
            "logging_level": logging.WARNING if quiet else logging.INFO,
            "log_to_driver": not quiet,
        }
        try:
            if address:
                ray.init(address=address, **kw)
            else:
                ray.init(num_cpus=local_cpus, **kw)
        except Exception as e:  # no cluster there, bad address, ...
            where = f"the Ray cluster at {address}" if address else "Ray"
            raise RuntimeError(
                f"--ray: cannot start or reach {where}: {type(e).__name__}: {e}".splitlines()[0]
            ) from e
        started = True
    try:
        check_ray_cpus(ray, cpus_per_task)
    except RuntimeError:
        if started:
            ray.shutdown()
        raise
    res = RunResult()
    remote = ray.remote(num_cpus=cpus_per_task)(_ray_scene)
    pending = {remote.remote(command, options, t.path, t.keys): t for t in tasks}

    def finish(gen, error):
        t = pending.pop(gen)
        out = SceneOutcome(t.path, error)
        res.outcomes.append(out)
        on_outcome(out)

    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for gen in ready:
                try:
                    ev = ray.get(next(gen))
                except StopIteration:
                    finish(gen, "the task ended without a result")
                    continue
                except Exception as e:  # noqa: BLE001 - a task that died (worker crash, ...)
                    finish(gen, f"Ray task failed: {type(e).__name__}: {e}".splitlines()[0])
                    continue
                if ev[0] == "frame":
                    on_frame(*ev[1:])
                else:
                    finish(gen, ev[2])
    except KeyboardInterrupt:
        res.interrupted = True
        for gen in pending:
            ray.cancel(gen)  # KeyboardInterrupt in the task: it drops its temporary copy
        deadline = time.monotonic() + 30
        for gen in pending:
            try:
                while time.monotonic() < deadline:
                    ray.get(next(gen), timeout=max(0.1, deadline - time.monotonic()))
            except Exception:  # noqa: BLE001, S110 - cancelled, as asked
                pass
    finally:
        if started:
            ray.shutdown()
    return res


def default_threads(workers: int) -> int:
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return max(1, cpus // max(1, workers))
