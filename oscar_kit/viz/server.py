"""A meshcat server on 127.0.0.1 that its creator starts and stops, and the ZMQ link to it.

meshcat-python's own launcher (``meshcat.Visualizer()`` without a URL) lets the web server
listen on every network interface and only stops it at interpreter exit. :class:`MeshcatServer`
instead runs meshcat's ZMQ/websocket bridge in a subprocess (``python -m
oscar_kit.viz._serve``) whose web server and ZMQ socket are bound to the loopback interface,
and stops that subprocess by its own pid: on :meth:`MeshcatServer.stop`, on leaving its
``with`` block, and at interpreter exit for any still running. The subprocess also exits by
itself once its parent process is gone, so a killed kernel leaves no server behind.

:class:`MeshcatConnection` is the client side: the small "window" interface that
``meshcat.Visualizer(window=...)`` drives (``send``, ``get_scene``, ``web_url``), with time-outs
so a dead server raises :class:`~oscar_kit.errors.ViewerError` instead of hanging.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import subprocess
import sys
import tempfile
import time
import webbrowser
from pathlib import Path
from types import TracebackType
from typing import Any

import zmq

from oscar_kit.errors import InvalidArgument, ViewerError

#: The only interface the servers started here listen on.
LOOPBACK_HOST = "127.0.0.1"
#: Default time to wait for a server to start or to answer one request [s].
DEFAULT_TIMEOUT_S = 20.0

_ZMQ_LINE = re.compile(r"^zmq_url=(\S+)\s*$", re.MULTILINE)
_WEB_LINE = re.compile(r"^web_url=(\S+)\s*$", re.MULTILINE)

# Servers started by this process and not yet stopped, by pid.
_RUNNING: dict[int, MeshcatServer] = {}


def running_server_pids() -> tuple[int, ...]:
    """Pids of the meshcat servers this process started and has not stopped yet."""
    return tuple(pid for pid, server in _RUNNING.items() if server.running)


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists (and is not a zombie)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    stat = Path(f"/proc/{pid}/stat")
    if stat.is_file():
        with contextlib.suppress(OSError, IndexError):
            return stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"
    return True


def _stop_all() -> None:
    for server in list(_RUNNING.values()):
        server.stop()


atexit.register(_stop_all)


class MeshcatServer:
    """A meshcat server subprocess bound to 127.0.0.1.

    Args:
        timeout_s: Longest wait for the server to report its URLs [s].

    Attributes:
        pid: Process id of the server.
        zmq_url: Where clients send commands (``tcp://127.0.0.1:PORT``).
        web_url: The page to open in a browser (``http://127.0.0.1:PORT/static/``).

    Raises:
        ViewerError: The server exited or did not report its URLs in time.
    """

    def __init__(self, *, timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        if not timeout_s > 0:
            raise InvalidArgument(f"timeout_s must be > 0 [s], got {timeout_s!r}")
        fd, log_name = tempfile.mkstemp(prefix="oscar-meshcat-", suffix=".log")
        self._log_path = Path(log_name)
        with os.fdopen(fd, "wb") as log:
            self._proc = subprocess.Popen(
                [
                    sys.executable,
                    "-u",
                    "-m",
                    "oscar_kit.viz._serve",
                    "--parent-pid",
                    str(os.getpid()),
                    "--log",
                    log_name,
                ],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                # Its own session: a Ctrl-C meant for the notebook or CLI does not kill it
                # mid-request; this object stops it.
                start_new_session=True,
            )
        self.pid: int = self._proc.pid
        _RUNNING[self.pid] = self
        try:
            self.zmq_url, self.web_url = self._wait_for_urls(timeout_s)
        except BaseException:
            self.stop()
            raise

    def _wait_for_urls(self, timeout_s: float) -> tuple[str, str]:
        deadline = time.monotonic() + timeout_s
        while True:
            text = self._log_path.read_text(errors="replace")
            zmq_match, web_match = _ZMQ_LINE.search(text), _WEB_LINE.search(text)
            if zmq_match and web_match:
                return zmq_match.group(1), web_match.group(1)
            if self._proc.poll() is not None:
                raise ViewerError(
                    f"the meshcat server exited with code {self._proc.returncode} before it "
                    f"started; its output:\n{text.strip()}"
                )
            if time.monotonic() > deadline:
                raise ViewerError(
                    f"the meshcat server did not start within {timeout_s:g} s; its output:\n"
                    f"{text.strip()}"
                )
            time.sleep(0.02)

    @property
    def running(self) -> bool:
        """Whether the server process is still alive."""
        return self._proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the server (SIGTERM, then SIGKILL after ``timeout_s``); idempotent."""
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        _RUNNING.pop(self.pid, None)
        self._log_path.unlink(missing_ok=True)

    def __enter__(self) -> MeshcatServer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        return f"MeshcatServer(pid={self.pid}, web_url={getattr(self, 'web_url', None)!r}, {state})"


class MeshcatConnection:
    """The client end of a meshcat server, as the window ``meshcat.Visualizer`` drives.

    Args:
        zmq_url: The server's command socket, e.g. ``tcp://127.0.0.1:6000``.
        timeout_s: Longest wait for one answer [s].

    Attributes:
        zmq_url: As given.
        web_url: The server's page, as the server reports it.

    Raises:
        ViewerError: The server does not answer within ``timeout_s``.
    """

    def __init__(self, zmq_url: str, *, timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        if not isinstance(zmq_url, str) or "://" not in zmq_url:
            raise InvalidArgument(f"zmq_url must look like 'tcp://127.0.0.1:6000', got {zmq_url!r}")
        if not timeout_s > 0:
            raise InvalidArgument(f"timeout_s must be > 0 [s], got {timeout_s!r}")
        self.zmq_url = zmq_url
        self.timeout_ms = round(timeout_s * 1000.0)
        self._context = zmq.Context()
        self._socket: zmq.Socket[bytes] | None = None
        self._connect()
        try:
            self.web_url = self._request([b"url"]).decode("utf-8")
        except ViewerError:
            self.close()
            raise
        # As meshcat's own window does: the server's websocket callbacks misbehave for a
        # socket that asked for the URL before a browser connected, so start afresh.
        self._connect()

    def _connect(self) -> None:
        if self._socket is not None:
            self._socket.close(linger=0)
        sock = self._context.socket(zmq.REQ)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.RCVTIMEO, self.timeout_ms)
        sock.setsockopt(zmq.SNDTIMEO, self.timeout_ms)
        sock.connect(self.zmq_url)
        self._socket = sock

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called (or the link broke)."""
        return self._socket is None

    def _request(self, frames: list[bytes]) -> bytes:
        if self._socket is None:
            raise ViewerError(f"the connection to {self.zmq_url} is closed")
        try:
            self._socket.send_multipart(frames)
            return self._socket.recv()
        except zmq.Again:
            # A REQ socket that missed its answer cannot be used again.
            self.close()
            raise ViewerError(
                f"the meshcat server at {self.zmq_url} did not answer within "
                f"{self.timeout_ms / 1000.0:g} s (is it running?)"
            ) from None

    def send(self, command: Any) -> None:
        """Send one meshcat command (``SetObject``, ``SetTransform``, ...) and wait for its ack."""
        import umsgpack  # meshcat's own dependency

        data = command.lower()
        reply = self._request(
            [data["type"].encode("utf-8"), data["path"].encode("utf-8"), umsgpack.packb(data)]
        )
        if reply != b"ok":
            raise ViewerError(f"the meshcat server refused {data['type']!r}: {reply!r}")

    def get_scene(self) -> str:
        """The server's scene as one self-contained HTML page."""
        return self._request([b"get_scene"]).decode("utf-8")

    def open(self) -> MeshcatConnection:
        """Open the page in the default web browser."""
        webbrowser.open(self.web_url, new=2)
        return self

    def close(self) -> None:
        """Close the socket (the server keeps running); idempotent."""
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None
            self._context.term()


__all__ = [
    "DEFAULT_TIMEOUT_S",
    "LOOPBACK_HOST",
    "MeshcatConnection",
    "MeshcatServer",
    "pid_alive",
    "running_server_pids",
]
