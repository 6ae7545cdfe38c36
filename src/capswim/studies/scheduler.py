"""An external Dask scheduler (``--scheduler``): its address checked, its handshake tried.

:func:`connect` returns a Client on a running scheduler or raises SweepError
(exit status 2) with one line that says what is wrong: a malformed address,
an address capswim cannot use (``inproc://``, ``tls://``, ``wss://``), a
refused port, a server that closes the connection or answers other than Dask,
or none that answers within ``--scheduler-timeout``.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import socket
import threading
from pathlib import Path

from ..errors import SweepError

__all__ = ["connect"]


_ADDRESS = re.compile(r"^(?:(?:tcp|tls|ws|wss)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(\d{1,5})/?$")


def _scheduler_address(scheduler: str) -> str:
    """The address of ``--scheduler``: itself, or the ``address`` of a scheduler JSON file."""
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise SweepError(f"--scheduler {scheduler!r}: expected tcp://HOST:PORT or a scheduler "
                         f"JSON file")
    if "://" in scheduler or not (scheduler.endswith(".json") or os.sep in scheduler):
        return scheduler
    try:
        info = json.loads(Path(scheduler).read_text(encoding="utf-8"))
        address = info["address"]
        if not isinstance(address, str):
            raise TypeError(address)
    except OSError as exc:
        raise SweepError(f"--scheduler {scheduler!r}: cannot read the scheduler file: "
                         f"{exc.strerror or exc}") from None
    except (ValueError, KeyError, TypeError):
        raise SweepError(f"--scheduler {scheduler!r}: not a Dask scheduler file (JSON with "
                         f"an 'address')") from None
    return address


def _handshake(address: str, timeout: float) -> None:
    """Open and close one Dask comm to ``address`` (its handshake included), or
    SweepError after ``timeout`` seconds: a port that accepts but never answers
    would otherwise keep ``Client()`` waiting for ever. Runs on a daemon thread
    with its own event loop, so that a hung handshake cannot block the caller."""
    from distributed.comm import connect as comm_connect

    errors: list[BaseException] = []

    async def attempt():
        # the outer bound a second later: Dask's own time-out says what its last try met
        comm = await asyncio.wait_for(comm_connect(address, timeout=timeout), timeout + 1.0)
        await comm.close()

    def target():
        try:
            asyncio.run(attempt())
        except BaseException as exc:  # noqa: BLE001 - reported to the caller below
            errors.append(exc)

    probe = threading.Thread(target=target, name="capswim-scheduler-probe", daemon=True)
    probe.start()
    probe.join(timeout + 2.0)
    if probe.is_alive() or errors:
        exc = errors[0] if errors and not probe.is_alive() else None
        raise SweepError(_handshake_failure(address, timeout, exc))


def _handshake_failure(address: str, timeout: float, exc: BaseException | None) -> str:
    """The one line that says how a Dask handshake with ``address`` failed: no answer in
    time, a connection closed without a word, or an answer that is not Dask's."""
    from distributed.comm import CommClosedError

    if isinstance(exc, OSError) and "Timed out" in str(exc) and isinstance(
            exc.__cause__, (CommClosedError, ConnectionError, EOFError)):
        exc = exc.__cause__                 # every try was accepted, then closed
    if exc is None or isinstance(exc, (asyncio.TimeoutError, TimeoutError)) or (
            isinstance(exc, OSError) and "Timed out" in str(exc)):
        return (f"the Dask scheduler at {address} did not answer within {timeout:g} s "
                f"(--scheduler-timeout)" + (f": {type(exc).__name__}" if exc else ""))
    if isinstance(exc, (CommClosedError, ConnectionError, EOFError)):
        return (f"the server at {address} accepted the connection and closed it without the "
                f"Dask handshake: is a Dask scheduler listening there? (check the address "
                f"and port)")
    text = str(exc).strip().splitlines()
    return (f"the server at {address} answered, but not as a Dask scheduler "
            f"({type(exc).__name__}{': ' + text[0][:120] if text else ''}): check the "
            f"address and port")


def connect(scheduler: str, *, timeout: float = 10.0):
    """A Client on a running scheduler, or SweepError within about ``timeout`` seconds.

    The address is checked first (``tcp://HOST:PORT``, ``HOST:PORT``, or a
    scheduler JSON file; a malformed one, an unknown host or a refused port
    fail at once); a port that accepts but never answers fails after
    ``timeout`` (``--scheduler-timeout``).
    """
    from distributed import Client

    address = _scheduler_address(scheduler)
    scheme = address.split("://", 1)[0] if "://" in address else "tcp"
    if scheme == "inproc":
        raise SweepError(f"--scheduler {scheduler!r}: an inproc:// address names a scheduler "
                         f"inside one Python process, not one capswim can reach; give "
                         f"tcp://HOST:PORT or a scheduler JSON file")
    if scheme in ("tls", "wss"):
        raise SweepError(f"--scheduler {scheduler!r}: a {scheme}:// scheduler needs Dask's TLS "
                         f"security settings (certificates), which capswim does not take; give a "
                         f"tcp:// or ws:// address, or run the study from a script with a "
                         f"distributed.Client of your own (run_sweep(client=...))")
    m = _ADDRESS.match(address)
    if m is None or not 0 < int(m.group(2)) < 65536:
        raise SweepError(f"--scheduler {scheduler!r}: malformed address {address!r}; "
                         f"expected tcp://HOST:PORT (port 1-65535) or a scheduler JSON file")
    host, port = m.group(1).strip("[]"), int(m.group(2))
    try:
        sock = socket.create_connection((host, port), timeout=min(timeout, 5.0))
    except OSError as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {address}: "
                         f"{exc.strerror or exc}") from None
    with sock:                 # a server that closes at once: said at once (Dask's own
        sock.settimeout(0.2)   # connect would retry that until the time-out)
        try:
            closed = sock.recv(1) == b""
        except (TimeoutError, socket.timeout):
            closed = False     # silent until spoken to, or slow: the handshake decides
        except OSError:
            closed = True      # reset by the peer
    if closed:
        raise SweepError(_handshake_failure(address, timeout, ConnectionError("closed")))
    _handshake(address if "://" in address else f"tcp://{address}", timeout)
    try:
        return Client(address, timeout=f"{timeout}s")
    except Exception as exc:  # noqa: BLE001 - whatever the client says, one line
        raise SweepError(_handshake_failure(address, timeout, exc)) from None
