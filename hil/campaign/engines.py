"""Where a campaign's cells run: a local process pool (default) or a Dask distributed cluster.

Both take CellTasks and yield (task, row) as cells finish, in any order; a row is what
hil.campaign.cell.run_cell returned, so every engine gives the same rows for the same cells.

ProcessPool: `workers` forked processes, one cell in flight each (a cell is ≥ 0.01 s of work; a
round trip through a pipe is ≈ 0.1 ms).  A worker that dies (killed, out of memory) is replaced;
the cell it was running is retried on a fresh worker and recorded as an "error" row only when its
worker dies MAX_ATTEMPTS times.  Workers ignore SIGINT: Ctrl-C reaches the parent, which stops them.

DaskEngine: `scheduler` joins a running cluster (tcp://HOST:PORT; its workers must be able to
import this package), `local_workers` starts a LocalCluster on 127.0.0.1 only, over TLS with
temporary credentials (`local_security`), one thread per worker process, no dashboard unless
`dashboard_address` asks for one.  At most IN_FLIGHT_PER_WORKER cells per worker are submitted at
a time, so a large campaign never sits in the scheduler's memory.  Dask reschedules the cells of a
dead worker itself; a cell that kills its workers repeatedly ends as KilledWorker, an "error" row.

Either engine runs any number of batches (`run` once per campaign, once per trial of `pmsm-bench tune`);
its owner calls `close()` at the end.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
from collections import deque
from collections.abc import Iterable, Iterator
from pathlib import Path

from hil.campaign.cell import CellTask, lost_cell, run_cell
from hil.errors import ConfigError, exit_text

MAX_ATTEMPTS = 2
IN_FLIGHT_PER_WORKER = 2
_STOP_TIMEOUT_S = 5.0


def default_workers() -> int:
    """All cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _worker_main(conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    while True:
        task = conn.recv()
        if task is None:
            return
        conn.send(run_cell(task))


class _Worker:
    def __init__(self, ctx) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.process.start()
        child.close()
        self.task: CellTask | None = None


class ProcessPool:
    """A pool of forked worker processes; see the module docstring."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be ≥ 1, got {workers}")
        self.workers = workers
        self.label = f"process pool, {workers} worker{'s' * (workers != 1)}"
        self._ctx = multiprocessing.get_context("fork")
        self._pool: list[_Worker] = []

    def run(self, tasks: Iterable[CellTask]) -> Iterator[tuple[CellTask, dict]]:
        pending = deque(tasks)
        attempts: dict[int, int] = {}
        self._pool = [_Worker(self._ctx) for _ in range(min(self.workers, len(pending)))]
        try:
            while pending or any(w.task is not None for w in self._pool):
                for i, worker in enumerate(self._pool):
                    if worker.task is None and pending:
                        try:
                            worker.conn.send(pending[0])
                        except OSError:  # it died idle, between two cells: replace it, the cell waits
                            worker.process.join()
                            print(f"campaign: worker PID {worker.process.pid} {exit_text(worker.process.exitcode)} while idle; "
                                  "replaced", file=sys.stderr)
                            self._pool[i] = _Worker(self._ctx)
                            continue
                        worker.task = pending.popleft()
                busy = [w for w in self._pool if w.task is not None]
                if not busy:  # every free worker was just replaced: assign again
                    continue
                ready = multiprocessing.connection.wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
                for i, worker in enumerate(self._pool):
                    if worker.task is None:
                        continue
                    if worker.conn in ready or worker.conn.poll():
                        try:
                            row = worker.conn.recv()
                        except (EOFError, OSError):  # the worker is gone: its pipe closed
                            worker.process.join(_STOP_TIMEOUT_S)
                        else:
                            task, worker.task = worker.task, None
                            yield task, row
                            continue
                    if worker.process.sentinel in ready or not worker.process.is_alive():
                        worker.process.join()
                        task, why = worker.task, exit_text(worker.process.exitcode)
                        attempts[task.index] = attempts.get(task.index, 0) + 1
                        self._pool[i] = _Worker(self._ctx)
                        if attempts[task.index] < MAX_ATTEMPTS:
                            print(f"campaign: worker PID {worker.process.pid} {why} during cell {task.index}; "
                                  "retrying it on a new worker", file=sys.stderr)
                            pending.appendleft(task)
                        else:
                            yield task, lost_cell(f"worker process {why}, on each of {MAX_ATTEMPTS} attempts")
        finally:
            self.close()

    def worker_pids(self) -> list[int]:
        """The PIDs of the running workers (none outside `run`)."""
        return [w.process.pid for w in self._pool]

    def close(self) -> None:
        """Stop every worker of this pool (by PID: SIGTERM, then SIGKILL after a grace time)."""
        pool, self._pool = self._pool, []
        for worker in pool:
            if worker.process.is_alive():
                if worker.task is None:
                    try:
                        worker.conn.send(None)
                    except OSError:
                        pass
                else:
                    worker.process.terminate()
        for worker in pool:
            worker.process.join(_STOP_TIMEOUT_S)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join()
            worker.conn.close()


def local_security():
    """TLS with a temporary self-signed key and certificate, held in memory only (Dask's
    Security.temporary(), which needs `cryptography`): the scheduler and the workers of --dask-local
    accept only peers with that certificate, so another local user cannot submit code to them."""
    from distributed.security import Security

    try:
        return Security.temporary()
    except ImportError:
        raise ConfigError("--dask-local", "TLS for the local cluster needs the `cryptography` package",
                          "pip install 'pmsm-bench[dask]'") from None


#: the command-line options that give --scheduler its TLS credentials (scheduler_security)
TLS_OPTIONS = ("--tls-ca-file", "--tls-cert", "--tls-key", "--dask-config")


def scheduler_security(scheduler: str, ca_file: str | None = None, cert: str | None = None,
                       key: str | None = None, dask_config: str | None = None):
    """The Dask `Security` to join `scheduler` with, or None for a plain tcp:// one; ConfigError naming the
    option when the credentials are missing, unreadable, or given for a tcp:// address.

    Either PEM files (the CA the cluster's certificates are signed by, this client's certificate and
    its key, which may sit in the certificate file) or a Dask YAML configuration file whose
    `distributed.comm.tls` (`ca-file`, `client.cert`, `client.key`, `ciphers`, `min-version`) and
    `distributed.comm.require-encryption` Dask reads as it does from ~/.config/dask; encryption is
    always required."""
    from distributed.security import Security

    tls = scheduler.startswith("tls://")
    files = {"--tls-ca-file": ca_file, "--tls-cert": cert, "--tls-key": key}
    given = [option for option, path in files.items() if path is not None]
    if dask_config is not None and given:
        raise ConfigError("--dask-config", f"takes the TLS settings from the file: give it or {', '.join(given)}, "
                                           "not both")
    if not tls:
        if given or dask_config is not None:
            raise ConfigError(given[0] if given else "--dask-config", f"TLS credentials need a tls:// scheduler, "
                              f"got {scheduler}", f"use {scheduler.replace('tcp://', 'tls://', 1)}")
        return None
    if dask_config is not None:
        return Security(require_encryption=True, **_tls_from_dask_config(Path(dask_config)))
    if ca_file is None or cert is None:
        raise ConfigError("--scheduler", f"{scheduler} speaks TLS and no credentials were given",
                          "give --tls-ca-file and --tls-cert (and --tls-key unless the certificate file holds "
                          "it), or --dask-config FILE (docs/campaigns.md)")
    for option, path in files.items():
        if path is not None and not Path(path).is_file():
            raise ConfigError(option, f"{path}: no such file")
    return Security(require_encryption=True, tls_ca_file=ca_file, tls_client_cert=cert, tls_client_key=key)


def _tls_from_dask_config(path: Path) -> dict:
    """Security's keyword arguments from the `distributed.comm.tls` section of a Dask YAML file."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError("--dask-config", f"{path}: not a readable YAML file ({exc})") from None
    tls = ((data or {}).get("distributed") or {}).get("comm", {}).get("tls") if isinstance(data, dict) else None
    if not isinstance(tls, dict) or not isinstance(tls.get("client"), dict):
        raise ConfigError("--dask-config", f"{path}: has no distributed.comm.tls.client section",
                          "give ca-file and client: {cert, key} under distributed.comm.tls")
    settings = {"tls_ca_file": tls.get("ca-file"), "tls_client_cert": tls["client"].get("cert"),
                "tls_client_key": tls["client"].get("key"), "tls_ciphers": tls.get("ciphers"),
                "tls_min_version": tls.get("min-version")}
    for name, key in (("tls_ca_file", "ca-file"), ("tls_client_cert", "client.cert")):
        if not settings[name]:
            raise ConfigError("--dask-config", f"{path}: distributed.comm.tls.{key} is missing")
    for name in ("tls_ca_file", "tls_client_cert", "tls_client_key"):
        value = settings[name]
        if value is not None and not Path(value).expanduser().is_file():
            raise ConfigError("--dask-config", f"{path}: {value}: no such file")
    return {name: value for name, value in settings.items() if value is not None}


class DaskEngine:
    """Cells as Dask tasks on a cluster joined (`scheduler`) or started on 127.0.0.1 (`local_workers`)."""

    def __init__(self, scheduler: str | None = None, local_workers: int | None = None,
                 dashboard_address: str | None = None, security=None) -> None:
        import logging

        option = "--scheduler" if scheduler is not None else "--dask-local"
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError(option, "needs Dask distributed, which is not installed",
                              "pip install 'pmsm-bench[dask]', or run on the process pool (--workers N)") from None
        self.cluster = None
        if scheduler is not None:
            try:
                self.client = Client(scheduler, timeout="10s", security=security)
            except (OSError, TimeoutError, TypeError, ValueError) as exc:  # TLS: a refused or unreadable certificate
                raise ConfigError(option, f"no Dask scheduler reachable at {scheduler} ({type(exc).__name__}: {exc})",
                                  "start one (dask scheduler --host 127.0.0.1), check its TLS credentials, "
                                  "or use --dask-local N") from None
            self.label = f"Dask cluster {scheduler}" + (" (TLS)" if security is not None else "")
        else:
            import dask

            # Dask's HTTP server listens even without a dashboard (health, metrics, info routes on :8787):
            # without routes it serves nothing; a dashboard only when `dashboard_address` asks for one
            routes = {} if dashboard_address else {"distributed.scheduler.http.routes": [],
                                                   "distributed.worker.http.routes": []}
            with dask.config.set(routes):
                self.cluster = LocalCluster(host="127.0.0.1", n_workers=local_workers, threads_per_worker=1,
                                            processes=True, dashboard_address=dashboard_address,
                                            security=local_security(), protocol="tls://",
                                            silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
            self.label = f"Dask LocalCluster at {self.cluster.scheduler_address} (TLS), {local_workers} workers"
        #: the scheduler's address (tls://… for --dask-local), for the campaign's log and summary
        self.address = self.client.scheduler.address
        self.workers = max(1, sum(self.client.nthreads().values()))

    def run(self, tasks: Iterable[CellTask]) -> Iterator[tuple[CellTask, dict]]:
        from distributed import as_completed

        pending = deque(tasks)
        futures = {}
        window = as_completed()
        try:
            while pending or futures:
                while pending and len(futures) < IN_FLIGHT_PER_WORKER * self.workers:
                    task = pending.popleft()
                    future = self.client.submit(run_cell, task, key=f"cell-{task.index}-{task.cell_id}", pure=False)
                    futures[future] = task
                    window.add(future)
                future = next(window)
                task = futures.pop(future)
                if future.status == "finished":
                    yield task, future.result()
                else:
                    exc = future.exception()
                    yield task, lost_cell(f"Dask: {type(exc).__name__}: {exc}")
                future.release()
        finally:  # the cluster stays up for the next run (every trial of `tune` is one); close() leaves it
            for future in futures:
                future.cancel()

    def close(self) -> None:
        """Leave the cluster (and stop a LocalCluster this engine started); idempotent."""
        if self.client.status != "closed":
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None
