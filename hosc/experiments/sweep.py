"""The sweep engine of hosc-experiment: many trials, each a pure function of its scenario text.

A sweep is a mapping from trial keys to scenario texts (hosc.scenario.dump_scenario). Each trial runs once, in
local worker processes (concurrent.futures) or on a Dask cluster (dask.distributed: a LocalCluster of N
single-threaded worker processes, or the scheduler at an address), and its metrics are written atomically to
`out/trials/<key>.json` the moment it finishes. Nothing is lost:

- a sweep that is interrupted resumes where it stopped: trials whose JSON exists are not run again;
- a trial that raises, or whose worker process dies, is recorded with an `error` entry and the sweep goes on;
- a progress line on stderr after each trial says how many are done, how many failed and how long is left.

Trials that save logs (`save_logs=True`) write them next to their JSON as `out/trials/<key>.npz`; on a cluster
of several machines `out` must be on a file system that all of them share.
"""

import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable

import numpy as np

PROGRESS_BAR_WIDTH = 24  # characters


class DaskMissingError(RuntimeError):
    """dask.distributed is needed for --scheduler or --dask and is not installed."""


def Strict(value):
    """The value with NaN and infinities as None (null), recursively, and numpy scalars as Python numbers:
    results.json is strict JSON. A trial that fell or failed has no error figure (null)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): Strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [Strict(v) for v in value]
    return value


def WriteAtomic(path: str, text: str) -> None:
    """Writes the file under a temporary name and renames it, so that a reader never sees half of it."""
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def WriteJson(path: str, data) -> None:
    WriteAtomic(path, json.dumps(Strict(data), indent=2, allow_nan=False) + "\n")


def _trial_function_default():
    from hosc.experiments.trial import RunTrial

    return RunTrial


def _call_trial(function: Callable, text: str, log_path: str | None) -> dict:
    """Runs one trial in a worker; an exception becomes the trial's `error` entry (the sweep goes on)."""
    start = time.perf_counter()
    try:
        result = function(text, log_path) if log_path is not None else function(text)
        return dict(result)
    except Exception as error:  # noqa: BLE001  (a failed trial is recorded, not raised)
        return {"error": f"{type(error).__name__}: {error}", "wall_time_s": time.perf_counter() - start}


class _Progress:
    """The progress line: a bar, trials done and failed, and the time left estimated from this session.

    Not tqdm: it is not among hosc's dependencies, and one plain line per finished trial reads the same in a
    sweep's log file (or a Dask worker's) as on a terminal, where a bar redrawn with carriage returns does not.
    """

    def __init__(self, total: int, already_done: int, already_failed: int, label: str, stream=None):
        self.total, self.done, self.failed = total, already_done, already_failed
        self._resumed = already_done
        self._label = label
        self._start = time.perf_counter()
        self._stream = stream if stream is not None else sys.stderr
        if already_done:
            print(
                f"{label}: resuming: {already_done} of {total} trials already done ({already_failed} failed), "
                f"{total - already_done} to run",
                file=self._stream,
                flush=True,
            )

    def update(self, result: dict) -> None:
        self.done += 1
        self.failed += 1 if "error" in result else 0
        elapsed = time.perf_counter() - self._start
        finished_here = self.done - self._resumed
        left = elapsed / finished_here * (self.total - self.done)
        filled = int(PROGRESS_BAR_WIDTH * self.done / max(self.total, 1))
        bar = "#" * filled + "." * (PROGRESS_BAR_WIDTH - filled)
        print(
            f"{self._label}: [{bar}] {self.done}/{self.total} trials done, {self.failed} failed, "
            f"about {left:.0f} s left",
            file=self._stream,
            flush=True,
        )


def _run_in_processes(function, todo: dict, log_paths: dict, workers: int, record) -> list[str]:
    """Runs the trials in a pool of `workers` processes; returns the keys whose worker died (in order)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    broken = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_call_trial, function, text, log_paths[key]): key for key, text in todo.items()}
        for future in as_completed(futures):
            key = futures[future]
            try:
                record(key, future.result())
            except BrokenProcessPool:
                broken.append(key)
    order = list(todo)
    return sorted(broken, key=order.index)


def _digest(log_path: str | None, text: str) -> str:
    return hashlib.sha1(f"{log_path}|{text}".encode()).hexdigest()[:16]


def _run_on_dask(function, todo: dict, log_paths: dict, client, record) -> None:
    from dask.distributed import as_completed

    # Dask reuses a result held under the same task key: the key names the trial, its scenario and where its logs
    # go, so that two sweeps on one cluster with a trial of the same name do not share results.
    futures = {
        client.submit(
            _call_trial,
            function,
            text,
            log_paths[key],
            key=f"hosc-trial-{key}-{_digest(log_paths[key], text)}",
            pure=False,
        ): key
        for key, text in todo.items()
    }
    for future in as_completed(list(futures)):
        key = futures[future]
        if future.status == "finished":
            record(key, future.result())
        else:
            # The task killed its workers (dask's KilledWorker) or could not be run.
            error = future.exception()
            record(key, {"error": f"{type(error).__name__}: {error}"})
        future.release()


def DaskClient(*, workers: int = 1, scheduler: str | None = None):
    """A dask.distributed Client: of the scheduler at `scheduler`, or of a LocalCluster of `workers`
    single-threaded worker processes (the controller's Python ticks hold the GIL, so threads would not help)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as error:
        raise DaskMissingError(
            "the Dask backend needs dask.distributed; install it with pip install 'dask[distributed]' "
            "(or hosc's `sweep` extra)"
        ) from error
    if scheduler is not None:
        return Client(scheduler)
    cluster = LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1"
    )
    return Client(cluster)


def RunSweep(
    trials: dict[str, str],
    out: str,
    *,
    workers: int = 1,
    client=None,
    function: Callable | None = None,
    save_logs: bool = False,
    label: str = "hosc-experiment",
    counts: dict | None = None,
) -> dict[str, dict]:
    """Runs every trial not yet finished under out/trials and returns the metrics of all of them by key.

    Args:
        trials: trial key (a file name: letters, digits, `_`, `-`, `.`) -> scenario text.
        workers: local worker processes, when no Dask `client` is given.
        client: a dask.distributed Client (see DaskClient) to run the trials on instead.
        function: the trial, `function(text)` or with logs `function(text, log_path)`, returning a dict of
            scalars; module-level so that it pickles (default: hosc.experiments.trial.RunTrial).
        save_logs: give each trial the path out/trials/<key>.npz to write its logs to; a finished trial
            without its logs (and without an error) is run again.
        counts: if given, its "trials" and "resumed" (those already finished under out/trials, not run here)
            are increased by this sweep's.
    """
    function = function if function is not None else _trial_function_default()
    folder = os.path.join(out, "trials")
    os.makedirs(folder, exist_ok=True)
    results, todo, log_paths = {}, {}, {}
    for key, text in trials.items():
        path = os.path.join(folder, f"{key}.json")
        log_paths[key] = os.path.join(folder, f"{key}.npz") if save_logs else None
        if os.path.exists(path):
            with open(path) as f:
                result = json.load(f)
            if not save_logs or "error" in result or os.path.exists(log_paths[key]):
                results[key] = result
                continue
        todo[key] = text
    progress = _Progress(len(trials), len(results), sum("error" in r for r in results.values()), label)
    if counts is not None:
        counts["trials"] = counts.get("trials", 0) + len(trials)
        counts["resumed"] = counts.get("resumed", 0) + len(results)

    def record(key: str, result: dict) -> None:
        results[key] = Strict(result)
        WriteJson(os.path.join(folder, f"{key}.json"), results[key])
        progress.update(results[key])

    if client is not None:
        if todo:
            _run_on_dask(function, todo, log_paths, client, record)
    else:
        # A worker process that dies breaks the whole pool, and the pool cannot tell which trial killed it:
        # the trials that were cut off are run again one at a time, where the first one cut off is the culprit.
        pending, pool_size = todo, workers
        while pending:
            broken = _run_in_processes(function, pending, log_paths, pool_size, record)
            if not broken:
                break
            if pool_size == 1:
                record(broken[0], {"error": "the worker process running this trial died"})
                broken = broken[1:]
            pending, pool_size = {key: todo[key] for key in broken}, 1
    return {key: results[key] for key in trials}


def WilsonInterval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (scipy's), which stays inside [0, 1] and is honest for rates
    near 1 and few trials, unlike the normal approximation; (0, 1) for no trials."""
    from scipy.stats import binomtest

    if trials == 0:
        return (0.0, 1.0)
    interval = binomtest(successes, trials).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(interval.low), float(interval.high))
