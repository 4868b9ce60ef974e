"""The Dask worker and scheduler settings docs/sweeps.md recommends for twin sweeps: Dask's own keys, the docs'
commands give each, and a real ``dask worker`` (``dask scheduler``) started with that command has them (the worker no
malloc trimming)."""
import contextlib
import copy
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time

import pytest

from helpers import ROOT

distributed = pytest.importorskip("distributed")
import dask  # noqa: E402 - with distributed loaded, dask.config holds its defaults

from scenarios.sweep.cluster import QUIET_SCHEDULER, QUIET_WORKERS, worker_environment  # noqa: E402

TRIM = "MALLOC_TRIM_THRESHOLD_"


def docs_command(after: str) -> str:
    """The shell command of docs/sweeps.md's first code block after the words ``after``, on one line."""
    docs = (ROOT / "docs" / "sweeps.md").read_text()
    tail = docs[docs.index(after):]
    block = re.search(r"```\n(.*?)```", tail, re.S)
    assert block, f"docs/sweeps.md: no code block after {after!r}"
    return block.group(1).replace("\\\n", " ").strip()


def docs_worker_command() -> str:
    """The shell command docs/sweeps.md gives for quiet workers."""
    return docs_command("Start the workers quieter")


def docs_scheduler_command() -> str:
    """The shell command docs/sweeps.md gives for a quiet scheduler on a machine that runs workers too."""
    return docs_command("start it quieter too")


def test_the_quiet_worker_settings_are_dasks_own_keys():
    """dask.config.set takes a key it does not know without a word: a misspelt one would quieten nothing."""
    for key in QUIET_WORKERS:
        dask.config.get(key)  # KeyError if Dask has no such setting
    assert dask.config.get(f"distributed.nanny.pre-spawn-environ.{TRIM}") is not None  # what the settings undo


def test_the_docs_command_sets_exactly_the_quiet_settings_as_dask_reads_them():
    words = shlex.split(docs_worker_command())
    env = dict(w.split("=", 1) for w in words[:words.index("dask")])
    assert env == worker_environment(QUIET_WORKERS)
    # as Dask reads its environment at start-up: merged into the defaults, key by key
    config = dask.config.update(copy.deepcopy(dask.config.config), dask.config.collect_env(env))
    for key, value in QUIET_WORKERS.items():
        assert dask.config.get(key, config=config) == value, key
    spawn = dask.config.get("distributed.nanny.pre-spawn-environ", config=config)
    assert spawn[TRIM] is None and spawn["OMP_NUM_THREADS"] == 1  # the nanny's other variables kept


def test_the_docs_scheduler_command_sets_exactly_the_quiet_scheduler_settings():
    words = shlex.split(docs_scheduler_command())
    assert words[-2:] == ["dask", "scheduler"], words
    env = dict(w.split("=", 1) for w in words[:-2])
    assert env == worker_environment(QUIET_SCHEDULER)
    for key in QUIET_SCHEDULER:
        assert dask.config.get(key) != QUIET_SCHEDULER[key], f"{key}: already Dask's default"


def test_a_local_cluster_made_inside_the_quiet_worker_settings_has_a_quiet_scheduler():
    """What docs/sweeps.md says of a LocalCluster from Python: QUIET_WORKERS quietens its scheduler too."""
    with dask.config.set(QUIET_WORKERS):
        with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
            assert _facts(cluster.scheduler)[:2] == _quiet_scheduler()[:2]  # (profiling: this process's setting)
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        assert _facts(cluster.scheduler)[:2] == (0.02, 0.5)


def test_worker_environment_gives_a_mapping_entry_as_the_mappings_variable():
    env = worker_environment({"distributed.admin.tick.interval": "1s",
                              "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                              "distributed.nanny.pre-spawn-environ.OMP_NUM_THREADS": 2})
    assert env == {"DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL": "1s",
                   "DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON": "{'MALLOC_TRIM_THRESHOLD_': None, 'OMP_NUM_THREADS': 2}"}


@contextlib.contextmanager
def _started(command: str, what: str):
    """``command`` run by bash in a session of its own, with this environment's ``dask`` and none of the caller's
    Dask or trim variables: yields ``wait_until(ready)``, which polls ``ready()`` for up to 120 s and fails with the
    process's own words if it exits first. The process is stopped at the end (TERM, then KILL)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_") and k != TRIM}
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    log = tempfile.TemporaryFile()  # (a file, not a pipe: a chatty process never blocks on it)
    proc = subprocess.Popen(["bash", "-c", command], env=env, stdout=subprocess.DEVNULL, stderr=log,
                            start_new_session=True)

    def wait_until(ready) -> None:
        deadline = time.monotonic() + 120
        while not ready():
            if proc.poll() is not None:
                log.seek(0)
                raise AssertionError(f"{what} exited: {log.read().decode()[-2000:]}")
            assert time.monotonic() < deadline, f"no {what} came up in 120 s"
            time.sleep(0.2)

    try:
        yield wait_until
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()


def _worker_facts(command: str) -> list:
    """Start ``command`` (a ``dask worker`` line, SCHEDULER for the address) against a fresh scheduler and return, for
    each worker it starts, its settings and its malloc trim variable, and each nanny's event loop tick (s)."""
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        address = cluster.scheduler_address.split("://", 1)[1]
        with _started(command.replace("SCHEDULER:8786", address), "dask worker") as wait_until:
            wait_until(lambda: client.scheduler_info()["workers"])
            workers = client.run(lambda: ({k: dask.config.get(k) for k in QUIET_WORKERS}, os.environ.get(TRIM)))
            ticks = client.run(lambda dask_worker: dask_worker._tick_interval, nanny=True)
            return [(*w, ticks.get(a)) for a, w in workers.items()]


def test_a_dask_worker_started_as_the_docs_say_has_the_settings_and_no_malloc_trim():
    command = docs_worker_command()
    plain = command[command.index("dask worker"):]
    got = _worker_facts(command)
    assert got and all(settings == QUIET_WORKERS for settings, _, _ in got), got
    assert all(trim is None for _, trim, _ in got), got
    tick = dask.utils.parse_timedelta(QUIET_WORKERS["distributed.admin.tick.interval"])
    assert {t for _, _, t in got} == {tick}, got  # the nannies took them too
    # the same command without the variables: Dask's nanny trims, its loop ticks every 20 ms
    defaults = _worker_facts(plain)
    assert defaults and all(trim == "65536" for _, trim, _ in defaults), defaults
    assert all(settings != QUIET_WORKERS for settings, _, _ in defaults)


def _scheduler_facts(command: str, tmp_path) -> tuple:
    """Start ``command`` (a ``dask scheduler`` line) on a free port and return its event loop's tick and its system
    monitor's interval (s), as the running scheduler has them."""
    info = tmp_path / f"scheduler-{time.monotonic_ns()}.json"
    with _started(f"{command} --port 0 --no-dashboard --scheduler-file {info}", "dask scheduler") as wait_until:
        wait_until(lambda: info.exists() and info.stat().st_size)
        with distributed.Client(json.loads(info.read_text())["address"], timeout=60) as client:
            return client.run_on_scheduler(_facts)


#: A running scheduler's event loop tick and system monitor interval (s), and whether its process profiles. (A
#: lambda: Dask sends it to the scheduler's process by value, where this test module cannot be imported.)
_facts = lambda dask_scheduler: (  # noqa: E731
    dask_scheduler._tick_interval, dask_scheduler.periodic_callbacks["monitor"].callback_time / 1000,
    dask.config.get("distributed.worker.profile.enabled"))


def _quiet_scheduler() -> tuple:
    """:func:`_facts` of a scheduler with QUIET_SCHEDULER."""
    return (*(dask.utils.parse_timedelta(QUIET_SCHEDULER[f"distributed.admin.{k}"])
              for k in ("tick.interval", "system-monitor.interval")),
            QUIET_SCHEDULER["distributed.worker.profile.enabled"])


def test_a_dask_scheduler_started_as_the_docs_say_ticks_monitors_and_profiles_less(tmp_path):
    assert _scheduler_facts(docs_scheduler_command(), tmp_path) == _quiet_scheduler()
    # the control: the same command without the variables keeps Dask's 20 ms tick, 0.5 s monitor and profiling
    assert _scheduler_facts("dask scheduler", tmp_path) == (0.02, 0.5, True)
