"""A study stopped with runs in flight prints capswim's line, not Dask's shutdown noise.

capswim.studies.shutdown: the filters and the worker's tqdm lock, and, end to end,
a local cluster closed while a capswim task runs (what Ctrl-C on a sweep and a
critical search that stops early do).
"""

from __future__ import annotations

import logging
import multiprocessing.synchronize
import subprocess
import sys
import textwrap

import pytest

from capswim.studies import shutdown

CANCELLED = ("Async instruction for <Task cancelled name=\"execute(('capswim', 'Ca=0.1', "
             "'0f3c'))\" coro=<Worker.execute() done>> ended with CancelledError")
NOISE = ("ended with CancelledError", "still alive after", "leaked semaphore")


def _kept(logger: logging.Logger, message: str) -> bool:
    """Whether ``logger``'s filters let a WARNING with ``message`` through."""
    return logger.filter(logger.makeRecord(logger.name, logging.WARNING, __file__, 0, message,
                                           None, None))


def test_drop_messages_needs_every_part():
    drop = shutdown.DropMessages(("ended with CancelledError", "('capswim', "))
    rec = logging.LogRecord("x", logging.WARNING, __file__, 0, "%s", (CANCELLED,), None)
    assert not drop.filter(rec)
    other = CANCELLED.replace("('capswim', ", "('someone-else', ")
    assert drop.filter(logging.LogRecord("x", logging.WARNING, __file__, 0, other, None, None))
    memory = "Worker is at 85% memory usage. Pausing worker."
    assert drop.filter(logging.LogRecord("x", logging.WARNING, __file__, 0, memory, None, None))


def test_quiet_worker_drops_only_capswims_cancellations_and_locks_tqdm_by_thread():
    from tqdm.auto import tqdm

    log = logging.getLogger(shutdown.WORKER_LOGGER)
    shutdown.quiet_worker()
    shutdown.quiet_worker()                         # idempotent: one filter
    assert sum(isinstance(f, shutdown.DropMessages) for f in log.filters) == 1
    assert not _kept(log, CANCELLED)
    assert _kept(log, CANCELLED.replace("capswim", "another-app"))
    assert _kept(log, "Worker is at 85% memory usage. Pausing worker.")
    lock = tqdm.get_lock()
    assert not isinstance(lock, multiprocessing.synchronize.SemLock)
    assert not isinstance(getattr(lock, "mp_lock", None), multiprocessing.synchronize.SemLock)


def test_quiet_local_cluster_drops_the_nannys_kill_message_while_open():
    log = logging.getLogger(shutdown.NANNY_LOGGER)
    kill = "Worker process still alive after 4.0 seconds, killing"
    before = list(log.filters)          # a session's local cluster may hold one already
    with shutdown.quiet_local_cluster():
        assert not _kept(log, kill)
        assert _kept(log, "Restarting worker")
    assert log.filters == before


SCRIPT = textwrap.dedent("""\
    import sys, time
    from pathlib import Path
    from capswim.studies import open_client, run_case

    def busy(config, out_dir, *, resume, progress):
        from tqdm.auto import tqdm
        tqdm(total=1, disable=True).close()     # what a run's disabled bar creates
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "started").touch()
        time.sleep(120)

    if __name__ == "__main__":
        case = Path(sys.argv[1]) / "case"
        with open_client(workers=1) as client:
            fut = client.submit(run_case, {}, str(case), runner=busy, pure=False,
                                key=("capswim", "Ca=0.1", "x"))
            deadline = time.monotonic() + 90
            while not (case / "started").exists() and time.monotonic() < deadline:
                time.sleep(0.2)
            client.cancel([fut], force=True)    # as RunPool does when a search stops early
        print("closed", (case / "started").exists())
""")


@pytest.mark.e2e
def test_a_cluster_closed_while_a_run_goes_on_prints_none_of_the_shutdown_noise(tmp_path):
    script = tmp_path / "stop_early.py"
    script.write_text(SCRIPT)
    done = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                          text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert "closed True" in done.stdout               # the run had started when it was cut
    for noise in NOISE:
        assert noise not in done.stderr, done.stderr
