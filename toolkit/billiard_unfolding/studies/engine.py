"""Run a sweep on ``dask.distributed``: batches of scenarios, one part file per batch, resumable.

* :func:`run_scenario` - one row of parameters -> the row with its metrics.  The solver
  is chosen by :func:`~.spec.method_for`: the closed form :func:`~billiard_unfolding.simulate_exact`
  (unfolding controller, e = 1, no noise, no saturation, continuous time), the CasADi
  hybrid model (continuous time, e < 1), or :func:`~.sampled.simulate_sampled` (h > 0).
* :func:`run_batch` - a list of rows -> a :class:`pandas.DataFrame`; one Dask task each.
* :func:`run_sweep` - the whole spec: by default a ``LocalCluster`` (2 worker processes,
  1 thread each) on this machine, or ``Client(scheduler)`` for an existing cluster; the
  same code either way.  Each finished batch is written by the client to
  ``OUT/parts/batch-NNNNN.parquet`` (so workers need no shared file system); a re-run
  skips the batches already there, then the table is assembled, sorted by ``sid``, into
  ``OUT/results.parquet`` (or ``.csv``).  ``OUT/sweep.json`` holds the spec and its
  digest: resuming into a directory of a different spec is refused.
"""

from __future__ import annotations

import json
import logging
import math
import os
import traceback
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .. import simulate
from ..exact import simulate_exact
from .metrics import metrics
from .sampled import check_sampled, sampled_metrics_batch, simulate_sampled
from .spec import SweepSpec, build_scenario, method_for

__all__ = ["Batch", "OutputInUseError", "SchedulerError", "SweepRun", "batch_table", "connect", "local_cluster",
           "run_batch", "run_sampled_rows", "run_scenario", "run_sweep", "simulate_row"]


def simulate_row(row: dict):
    """``(method, SimulationResult, impact count)`` of one scenario row."""
    method = method_for(row)
    sc = build_scenario(row)
    if method == "exact":
        # impacts are the crossings of q_inf with the lattice k L, counted on the closed form
        r = simulate_exact(sc, impacts="count")
        return method, r, r.info["impact_count"]
    if method == "hybrid":
        r = simulate(sc, method="hybrid")
        return method, r, len(r.impacts)
    r = simulate_sampled(sc, controller=row["controller"], h=row["h"], noise_std=row["noise_std"],
                         saturation=row["saturation"], seed=row["noise_seed"], observer=row["observer"])
    return method, r, len(r.impacts)


def run_scenario(row: dict, tolerance: float = 1e-3) -> dict:
    """One scenario's row of the table: its parameters, ``method``, the metrics and ``error``.

    A scenario that raises gets NaN metrics, ``converged = False`` and the message in
    ``error`` (the sweep goes on).

    Examples
    --------
    >>> from billiard_unfolding.studies.spec import SweepSpec
    >>> row = SweepSpec.from_dict({"base": {"horizon": 60.0, "points": 601}}).scenarios()[0]
    >>> out = run_scenario(row)
    >>> out["method"], out["converged"], out["impacts"]
    ('exact', True, 36)
    """
    out = dict(row)
    try:
        method, r, n_imp = simulate_row(row)
        out["method"] = method
        out.update(metrics(r, tolerance, impacts=n_imp))
        out["error"] = ""
    except Exception as exc:  # recorded, not raised: one bad scenario must not stop a sweep
        out["method"] = ""
        out.update(converged=False, t_conv=math.nan, final_error=math.nan, peak_u=math.nan, impacts=-1,
                   tail_median=math.nan, tail_p95=math.nan)
        out["error"] = f"{type(exc).__name__}: {exc}"
        logging.getLogger(__name__).debug("scenario %s failed:\n%s", row.get("sid"), traceback.format_exc())
    return out


class Batch:
    """A batch of scenario rows, opaque to Dask.

    Dask walks every list, tuple and dict of a task's arguments looking for futures; for
    a batch of plain dicts that walk cost the client ~0.1 ms per scenario (measured), more
    than a closed-form scenario itself.  Wrapped, the batch is only pickled.
    """

    __slots__ = ("rows",)

    def __init__(self, rows: list[dict]):
        self.rows = rows

    def __getstate__(self):
        return self.rows

    def __setstate__(self, rows):
        self.rows = rows


def _failed(row: dict, exc: Exception) -> dict:
    out = dict(row)
    out["method"] = ""
    out.update(converged=False, t_conv=math.nan, final_error=math.nan, peak_u=math.nan, impacts=-1,
               tail_median=math.nan, tail_p95=math.nan)
    out["error"] = f"{type(exc).__name__}: {exc}"
    return out


def _sampled_key(row: dict):
    """Rows with the same key run in one compiled call (same controller, period, samples, ...)."""
    try:
        if method_for(row) != "sampled":
            return None
        return (row["controller"], float(row["h"]), row["observer"], float(row["saturation"]),
                max(1, round(row["horizon"] / row["h"])))
    except Exception:
        return None


def run_sampled_rows(rows: list[dict], tolerance: float = 1e-3) -> list[dict]:
    """Rows of one :func:`_sampled_key` -> their table rows, advanced together (compiled loop).

    The same numbers as :func:`run_scenario` row by row (the same C per scenario).
    """
    out: list[dict | None] = [None] * len(rows)
    good, scenarios = [], []
    for i, row in enumerate(rows):
        try:
            sc = build_scenario(row)
            check_sampled(sc, row["controller"], row["h"], row["noise_std"], row["saturation"], 1e-6,
                          row["observer"])
        except Exception as exc:
            out[i] = _failed(row, exc)
            continue
        good.append(i)
        scenarios.append(sc)
    if good:
        row0 = rows[good[0]]
        try:
            results = sampled_metrics_batch(scenarios, row0["controller"], row0["h"],
                                            [rows[i]["noise_std"] for i in good], row0["saturation"],
                                            [rows[i]["noise_seed"] for i in good], observer=row0["observer"],
                                            tol=tolerance)
        except Exception as exc:  # recorded for each row of the call, not raised: the sweep goes on
            results = [exc] * len(good)
        for i, r in zip(good, results, strict=True):
            if isinstance(r, Exception):
                out[i] = _failed(rows[i], r)
                continue
            if isinstance(r, str):
                out[i] = _failed(rows[i], RuntimeError(r))
                continue
            o = dict(rows[i])
            o["method"] = "sampled"
            o.update(r)
            o["error"] = ""
            out[i] = o
    return out  # type: ignore[return-value]


def run_batch(rows: list[dict] | Batch, tolerance: float = 1e-3) -> pd.DataFrame:
    """A batch of rows -> a DataFrame (one Dask task).

    Sampled rows that share a controller, period, observer, saturation and number of
    samples are advanced together in one compiled call (:func:`run_sampled_rows`); the
    others run one by one (:func:`run_scenario`).
    """
    if isinstance(rows, Batch):
        rows = rows.rows
    out: list[dict | None] = [None] * len(rows)
    groups: dict = {}
    for i, row in enumerate(rows):
        key = _sampled_key(row)
        if key is None:
            out[i] = run_scenario(row, tolerance)
        else:
            groups.setdefault(key, []).append(i)
    for idx in groups.values():
        for i, o in zip(idx, run_sampled_rows([rows[i] for i in idx], tolerance), strict=True):
            out[i] = o
    return _frame(out)


def _frame(records: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame.from_records(records)
    df["converged"] = df["converged"].astype(bool)
    df["impacts"] = df["impacts"].astype("int64")
    return df


@dataclass(frozen=True)
class SweepRun:
    """What :func:`run_sweep` did: the table, where it is, which batches ran or were reused."""

    table: pd.DataFrame
    path: Path
    computed: tuple[int, ...]
    skipped: tuple[int, ...]


def _part(out: Path, b: int) -> Path:
    return out / "parts" / f"batch-{b:05d}.parquet"


def batch_table(rows: list[dict] | Batch, tolerance: float = 1e-3):
    """:func:`run_batch` as a :class:`pyarrow.Table` (what a Dask task returns).

    The pandas -> Arrow conversion happens where the batch ran, so the client, which
    shares the machine with a LocalCluster's workers, only writes the part file.
    """
    import pyarrow as pa

    return pa.Table.from_pandas(run_batch(rows, tolerance), preserve_index=False)


def _write_part(table, path: Path) -> None:
    import pyarrow.parquet as pq

    tmp = path.with_suffix(".tmp")
    if tmp.is_symlink():
        tmp.unlink()
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class OutputInUseError(ValueError):
    """The output directory holds the part files of a sweep of another spec.

    ``out`` is the directory; the command line turns this into a message in its own words
    (``--out``, ``--fresh``).
    """

    def __init__(self, out: Path):
        self.out = out
        super().__init__(f"{out} holds the parts of a different sweep (the spec changed); use another "
                         "output directory or fresh=True to discard them")


def _inside(out: Path, path: Path) -> Path:
    """``path`` if it resolves to a place inside ``out`` (a symlinked ``parts`` or part file may not lead out)."""
    root = out.resolve()
    where = path.parent.resolve() / path.name if path.is_symlink() else path.resolve()
    if root != where and root not in where.parents:
        raise ValueError(f"{path} leads outside the output directory {out} (to {where}); "
                         "the sweep writes and deletes only inside it")
    return path


def _check_out(spec: SweepSpec, out: Path, n_batches: int, fresh: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    parts = _inside(out, out / "parts")
    if parts.is_symlink():
        raise ValueError(f"{parts} is a symbolic link; the sweep keeps its part files in a folder of its own")
    parts.mkdir(exist_ok=True)
    meta = _inside(out, out / "sweep.json")
    if fresh:
        for p in parts.glob("batch-*.parquet"):
            _inside(out, p).unlink()  # a symlinked part file: the link goes, not what it points to
    elif meta.exists():
        old = json.loads(meta.read_text())
        if old.get("digest") != spec.digest():
            raise OutputInUseError(out)
    meta.write_text(json.dumps({"name": spec.name, "digest": spec.digest(), "batches": n_batches,
                                "spec": spec.to_dict()}, indent=1, default=str))


#: glibc trim threshold for the LocalCluster's workers.  Dask's nanny sets
#: ``MALLOC_TRIM_THRESHOLD_=65536`` by default, which also switches off glibc's dynamic
#: mmap threshold: every temporary numpy array above 128 KiB is then mapped and unmapped,
#: and the closed-form solver ran 17-20 % slower per scenario in the workers than in one
#: process (measured).  128 MiB keeps glibc's speed; memory is still trimmed past it.
MALLOC_TRIM_THRESHOLD = 128 * 2**20


#: Dask settings of the LocalCluster: besides the malloc threshold, the statistical
#: profiler of the workers is off and the memory / system monitors poll every 1 s / 2 s
#: instead of 100 ms / 500 ms (their CPU, idle, fell from ~2 % to ~0.4 % per process).
CLUSTER_CONFIG = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": MALLOC_TRIM_THRESHOLD,
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}


def local_cluster(workers: int = 2):
    """The sweep's default ``LocalCluster``: ``workers`` processes of 1 thread.

    Its scheduler's HTTP server (dashboard) listens on a free port: with Dask's default,
    8787, a second cluster on the same machine (another sweep) fails or warns.
    """
    import dask
    from dask.distributed import LocalCluster

    with dask.config.set(CLUSTER_CONFIG):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                            dashboard_address=":0", silence_logs=logging.ERROR)


class SchedulerError(RuntimeError):
    """The Dask scheduler at the given address could not be reached (message: address and cause)."""


def connect(address: str, timeout: float = 5.0):
    """A :class:`dask.distributed.Client` of the scheduler at ``address``, or :class:`SchedulerError`.

    Fails within about ``timeout`` seconds (a refused or unreachable address, a wrong
    protocol) with the address and the cause, instead of Dask's retries and raw ``OSError``.
    """
    from dask.distributed import Client
    from distributed.comm.addressing import parse_address
    from distributed.comm.registry import get_backend

    timeout = float(timeout)
    if not timeout > 0:
        raise ValueError(f"connect_timeout must be > 0 seconds, got {timeout!r}")
    try:  # a wrong scheme or a malformed address, before Dask tries (and leaves a Client behind)
        scheme, loc = parse_address(str(address))
        get_backend(scheme)
        if not loc:
            raise ValueError("no host in the address")
    except (ValueError, TypeError) as exc:
        raise SchedulerError(f"bad Dask scheduler address {address!r}: {exc}") from None
    import asyncio

    try:
        asyncio.get_running_loop()
        in_loop = True  # (a notebook): no probe, Dask's own timeout applies
    except RuntimeError:
        in_loop = False
    if scheme == "tcp":  # a refused port fails at once here; Dask would retry until the timeout
        import socket

        from distributed.comm.addressing import parse_host_port

        try:
            socket.create_connection(parse_host_port(loc), timeout=timeout).close()
        except (OSError, ValueError, TypeError) as exc:
            cause = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            raise SchedulerError(f"could not connect to the Dask scheduler at {address!r}: {cause}") from None
    if not in_loop:
        try:  # Dask's own handshake, without a Client (a failed Client lingers and blocks at exit)
            ident = _bounded(_identity, str(address), timeout)
        except Exception as exc:  # refused, unreachable, timed out, not speaking Dask's protocol
            text = str(exc).splitlines()[0] if str(exc) else ""
            if isinstance(exc, MemoryError):  # its first bytes, read as a frame length, were absurd
                text = "the reply is not Dask's protocol (another kind of server listens there, e.g. HTTP)"
            elif isinstance(exc, TimeoutError) and not text:
                text = "no answer (the port accepts connections but does not speak Dask's protocol)"
            cause = getattr(exc, "strerror", None) or text or type(exc).__name__
            raise SchedulerError(f"could not connect to the Dask scheduler at {address!r} within "
                                 f"{timeout:g} s: {cause}") from None
        if not isinstance(ident, dict) or ident.get("type") != "Scheduler":
            raise SchedulerError(f"{address!r} answered, but not as a Dask scheduler")
    return Client(address, timeout=timeout)


def _bounded(probe, address: str, timeout: float):
    """``probe(address, timeout)`` run in its own event loop and thread, given up on after ``timeout`` s.

    A server that accepts the connection and never answers can keep Dask's handshake (and
    the shutdown of its event loop) waiting past any timeout of its own; the caller here
    waits for the thread at most ``timeout`` seconds (plus 0.5 s), then leaves it behind
    as a daemon.
    """
    import asyncio
    import threading

    box: dict = {}

    def target():
        try:
            box["value"] = asyncio.run(asyncio.wait_for(probe(address, timeout), timeout))
        except BaseException as exc:  # handed to the caller
            box["error"] = exc

    th = threading.Thread(target=target, name="scheduler-probe", daemon=True)
    th.start()
    th.join(timeout + 0.5)
    if "error" in box:
        raise box["error"]
    if "value" not in box:
        raise TimeoutError(f"no answer within {timeout:g} s (the port accepts connections but says nothing)")
    return box["value"]


async def _identity(address: str, timeout: float):
    """The ``identity`` reply of the Dask server at ``address``."""
    import asyncio

    from distributed.comm import connect as comm_connect

    comm = await comm_connect(address, timeout=f"{timeout}s")
    try:
        await asyncio.wait_for(comm.write({"op": "identity", "reply": True}), timeout)
        return await asyncio.wait_for(comm.read(), timeout)
    finally:
        comm.abort()


def run_sweep(spec: SweepSpec, out: str | Path, *, scheduler: str | None = None, client=None,
              workers: int = 2, in_process: bool = False, progress: bool | str = True,
              fresh: bool = False, fmt: str = "parquet", connect_timeout: float = 5.0) -> SweepRun:
    """Run ``spec`` into the directory ``out`` and return the assembled table.

    Parameters
    ----------
    spec : SweepSpec
    out : output directory (parts in ``out/parts``, table ``out/results.parquet|csv``).
    scheduler : address of an existing Dask scheduler (``tcp://host:8786``); default: a
        ``LocalCluster`` with ``workers`` processes of 1 thread, started and closed here.
    client : an existing :class:`dask.distributed.Client` to use instead (tests, notebooks).
    in_process : run the same batches in this process, without Dask (benchmarks, debugging).
    progress : show a progress bar (tqdm over ``as_completed``); a string is the bar's label
        (default ``"sweep"``).
    fresh : delete the part files of an earlier run first.
    fmt : ``"parquet"`` or ``"csv"`` for the assembled table.
    connect_timeout : seconds to wait for ``scheduler``; past it :class:`SchedulerError`
        is raised before anything is written to ``out``.
    """
    if fmt not in ("parquet", "csv"):
        raise ValueError(f"fmt must be 'parquet' or 'csv', got {fmt!r}")
    out = Path(out)
    batches = spec.batches()
    own = None
    if scheduler is not None and client is None and not in_process:
        client = own = connect(scheduler, connect_timeout)  # before anything is written
    try:
        return _sweep(spec, out, batches, client, workers, in_process, progress, fresh, fmt)
    finally:
        if own is not None:
            own.close()


def _sweep(spec, out, batches, client, workers, in_process, progress, fresh, fmt) -> SweepRun:
    _check_out(spec, out, len(batches), fresh)
    todo = [b for b in range(len(batches)) if not _part(out, b).exists()]
    skipped = tuple(b for b in range(len(batches)) if b not in set(todo))
    frames: dict = {}  # batch -> pyarrow.Table
    if todo:
        if in_process:
            bar = _bar(len(todo), progress)
            for b in todo:
                frames[b] = batch_table(batches[b], spec.tolerance)
                _write_part(frames[b], _part(out, b))
                bar.update(1)
            bar.close()
        else:
            _run_dask(batches, todo, spec.tolerance, out, client, workers, progress, frames)
    import pyarrow as pa
    import pyarrow.parquet as pq

    for b in skipped:
        frames[b] = pq.read_table(_part(out, b))
    table = pa.concat_tables([frames[b] for b in range(len(batches))]).to_pandas()
    table = table.sort_values("sid", kind="stable").reset_index(drop=True)
    path = out / f"results.{fmt}"
    if fmt == "parquet":
        table.to_parquet(path, index=False)
    else:
        table.to_csv(path, index=False, float_format="%.17g")
    return SweepRun(table=table, path=path, computed=tuple(todo), skipped=skipped)


def _bar(total: int, progress: bool | str):
    from tqdm import tqdm

    label = progress if isinstance(progress, str) else "sweep"
    return tqdm(total=total, unit="batch", desc=label, disable=not progress, leave=True)


def _run_dask(batches, todo, tolerance, out, client, workers, progress, frames) -> None:
    from dask.distributed import Client, as_completed

    own_cluster = own_client = None
    try:
        if client is None:
            own_cluster = local_cluster(workers)
            client = own_client = Client(own_cluster)
        futures = {client.submit(batch_table, Batch(batches[b]), tolerance, pure=False): b for b in todo}
        bar = _bar(len(todo), progress)
        try:
            for fut in as_completed(futures):
                b = futures[fut]
                frames[b] = fut.result()
                _write_part(frames[b], _part(out, b))
                bar.update(1)
        finally:
            bar.close()
            for f in futures:
                f.cancel()
    finally:
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()

