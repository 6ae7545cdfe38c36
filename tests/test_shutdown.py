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


@pytest.mark.e2e
@pytest.mark.timeout(240)
def test_ctrl_c_stops_a_sweeps_runs_at_their_own_checkpoint_in_one_line(tmp_path):
    """A terminal's Ctrl-C (SIGINT to the whole process group) during ``capswim sweep`` on a
    local cluster: the workers ignore it, capswim asks each running case to stop, each
    checkpoints the step it had reached (past its last regular checkpoint), and the
    command ends with exit 130 and its one line; the same command then finishes both."""
    import json
    import os
    import signal
    import time
    from pathlib import Path

    from capswim.config import config_to_toml, load_config
    from conftest import TINY_RUN

    tests = Path(__file__).resolve().parent
    base = load_config(overrides=[*TINY_RUN, "run.t_end=20.0", "run.checkpoint_interval=1.0"])
    (tmp_path / "base.toml").write_text(config_to_toml(base))
    (tmp_path / "sw.toml").write_text('base = "base.toml"\n[vary]\n"capsule.Ca" = [0.1, 0.2]\n')
    env = {**os.environ, "FAKESIM_SLEEP": "0.02",
           "PYTHONPATH": os.pathsep.join([str(tests), os.environ.get("PYTHONPATH", "")])}
    argv = [sys.executable, "-m", "fakesim", "sweep", str(tmp_path / "sw.toml"), "--out",
            str(tmp_path / "out"), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=lambda: (os.setsid(), signal.signal(
                                signal.SIGINT, signal.SIG_DFL)))
    cases = [tmp_path / "out" / "cases" / name for name in ("Ca=0.1", "Ca=0.2")]
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not all(
                json.loads((c / "summary.json").read_text() or "{}").get("t_end", 0) >= 1.0
                if (c / "summary.json").is_file() else False for c in cases):
            time.sleep(0.1)                            # both past their checkpoint at t = 1
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["capswim: interrupted; run the same command again to "
                                        "resume"], err
    for c in cases:
        s = json.loads((c / "summary.json").read_text())
        assert s["status"] == "stopped" and s["t_end"] % 1.0 > 1e-9, s   # off the grid of 1.0
        assert not (c / "STOP").exists()
    env.pop("FAKESIM_SLEEP")
    again = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "2 cases, 2 completed, 0 failed" in again.stdout
