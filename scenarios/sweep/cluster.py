"""Running a sweep's runs on a Dask distributed cluster."""
from __future__ import annotations

import re
import time

from .execute import _lost_record, execute_run
from .spec import SweepError


def _distributed():
    try:
        import distributed
    except ImportError as e:
        raise SweepError("--dask needs the Dask distributed package, an optional extra: "
                         "pip install 'arm-twin-rig[sweep]' (or: pip install distributed)") from e
    return distributed


#: Dask settings for the workers of a twin sweep (docs/sweeps.md recommends them; benchmarks/bench_sweep.py measures
#: them against the defaults). A twin run is one busy Python thread, and each of the worker's own periodic tasks (the
#: statistical profiler every 10 ms, the event loop's tick every 20 ms, the memory monitor every 100 ms, the system
#: monitor every 500 ms) takes the GIL from it while it works. Here the profiler is off and the others run every
#: second or two; a worker past its memory limit is then paused or restarted within a second, not 0.1 s. The nanny
#: also starts its worker without Dask's ``MALLOC_TRIM_THRESHOLD_=65536``: with it glibc hands freed memory back at
#: once and maps every large block afresh, and a twin run takes several times the page faults (bench_sweep measures
#: what that costs); without it, memory a run freed stays with the worker for the next.
QUIET_WORKERS = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                 "distributed.admin.system-monitor.interval": "2s", "distributed.worker.memory.monitor-interval": "1s",
                 "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}

#: The same for a scheduler whose machine runs workers too (one machine's cluster, a ``LocalCluster``): its event
#: loop ticks every 20 ms and its system monitor runs every 500 ms by default, and on Python 3.12 and later a
#: profiler samples its event loop every 10 ms (Dask's worker profiling key turns that off too), each time taking a
#: core from a run. Keys of :data:`QUIET_WORKERS`, so a ``LocalCluster`` made inside
#: ``dask.config.set(QUIET_WORKERS)`` has both.
QUIET_SCHEDULER = {key: QUIET_WORKERS[key] for key in ("distributed.worker.profile.enabled",
                                                       "distributed.admin.tick.interval",
                                                       "distributed.admin.system-monitor.interval")}


def worker_environment(settings: dict) -> dict:
    """``settings`` (dotted Dask keys) as the environment variables ``dask worker`` reads them from: ``DASK_`` and the
    key, ``__`` for each dot. Dask lower-cases those names, so a setting inside a mapping of environment variables
    (``distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_``) is given as the mapping's own variable, holding
    a Python literal of the names inside it (None: not set)."""
    env, inner = {}, {}
    for key, value in settings.items():
        parent, _, last = key.rpartition(".")
        if last != last.lower():
            inner.setdefault(parent, {})[last] = value
        else:
            env[_env_name(key)] = str(value)
    for parent, values in inner.items():
        env[_env_name(parent)] = repr(values)
    return env


def _env_name(key: str) -> str:
    return "DASK_" + key.upper().replace(".", "__").replace("-", "_")


#: A scheduler address as ``--dask`` takes it: ``[PROTOCOL://]HOST:PORT`` (or an in-process cluster's ``inproc://...``).
ADDRESS = re.compile(r"^(?:inproc://\S+|(?:[a-z][a-z0-9+]*://)?(?:\[[0-9a-fA-F:.]+\]|[^\s:/\[\]]+):\d{1,5})$")


def check_address(address) -> None:
    """SweepError unless ``address`` is a cluster or client object or a ``[PROTOCOL://]HOST:PORT`` string (checked
    before anything runs, so a bad one is named even when every run is already done)."""
    if isinstance(address, str) and not ADDRESS.match(address):
        raise SweepError(f"--dask {address!r}: expected a scheduler address, PROTOCOL://HOST:PORT (tcp://10.0.0.5:8786; "
                         "`dask scheduler` prints it)")


def dask_client(address):
    """A :class:`distributed.Client` for ``address`` (``tcp://host:port``), a cluster object or a client."""
    distributed = _distributed()
    if hasattr(address, "scheduler_address") and not isinstance(address, distributed.Client):
        address = address.scheduler_address  # a LocalCluster or any deployed cluster object
    if isinstance(address, distributed.Client):
        return address, False
    try:
        return distributed.Client(address, timeout="10s"), True
    except (OSError, TimeoutError) as e:
        raise SweepError(f"--dask {address}: cannot reach a Dask scheduler there ({e}); start one with "
                         "`dask scheduler` and workers with `dask worker ADDRESS --nworkers auto --nthreads 1` "
                         "(docs/sweeps.md gives the settings to start them with)") from e
    except Exception as e:  # noqa: BLE001 - whatever answered there, read as Dask's protocol, made no sense
        raise SweepError(f"--dask {address}: something answers there, but not as a Dask scheduler (reading its "
                         f"answer as Dask's protocol: {type(e).__name__}: {str(e)[:120]}); is that the "
                         "address `dask scheduler` printed?") from e


def run_dask(address, payloads, on_result) -> None:
    """Send every run to a Dask cluster and report each record as it comes back.

    Runs are submitted as worker threads free up (never more in flight than
    the cluster has threads), so a worker that dies holds only the run it was
    running. The scheduler retries that run on another worker up to its
    ``allowed-failures`` (default 3); after that it is reported as ``lost``
    with Dask's ``KilledWorker`` message. Nothing else is lost.
    """
    import uuid

    distributed = _distributed()
    client, own = dask_client(address)
    from distributed import as_completed

    tag = uuid.uuid4().hex[:6]
    todo = list(payloads)[::-1]
    inflight: dict = {}
    ac = as_completed()
    checked = [0.0, 1]

    def slots() -> int:
        now = time.monotonic()
        if now - checked[0] > 2.0:  # the cluster may grow or shrink while we run
            checked[0] = now
            checked[1] = max(1, sum(client.nthreads().values()))
        return checked[1]

    def top_up():
        n = slots()
        while todo and len(inflight) < n:
            p = todo.pop()
            fut = client.submit(execute_run, p, key=f"rig-sweep-{p['run_id']}-{tag}", pure=False, retries=0)
            inflight[fut] = p
            ac.add(fut)

    try:
        top_up()
        for fut in ac:
            p = inflight.pop(fut)
            try:
                rec = fut.result()
            except Exception as e:  # noqa: BLE001 - KilledWorker, CancelledError, a worker-side failure
                status = "lost" if isinstance(e, distributed.KilledWorker) else "error"
                rec = _lost_record(p, status, _failure_text(e, distributed))
            fut.release()
            top_up()
            on_result(rec)
    except BaseException:
        client.cancel(list(inflight))
        raise
    finally:
        if own:
            client.close()


def _failure_text(e: Exception, distributed) -> str:
    """What a run's future raised, for its record; a KilledWorker's from its fields."""
    if isinstance(e, distributed.KilledWorker):
        return (f"KilledWorker: Attempted to run task {e.task!r} on {e.allowed_failures + 1} different workers, "
                "but all those workers died while running it (a worker process died each time)")
    return f"{type(e).__name__}: {e}"
