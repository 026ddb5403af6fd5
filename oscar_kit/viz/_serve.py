"""Entry point of the meshcat server subprocess that :class:`~oscar_kit.viz.server.MeshcatServer`
starts: meshcat's ZMQ/websocket bridge with its web server bound to 127.0.0.1 only.

Prints ``zmq_url=...`` and ``web_url=...`` (one line each) once it listens, then serves until it
is terminated or its parent process (``--parent-pid``) is gone. Orphaned, it also removes its
own log (``--log``), which the parent would have removed when stopping it.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import tornado.ioloop
import tornado.web
from meshcat.servers import zmqserver

LOOPBACK_HOST = "127.0.0.1"
_PARENT_CHECK_MS = 1000


class _LoopbackApplication(tornado.web.Application):
    """A tornado application whose ``listen`` binds the loopback interface only."""

    def listen(self, port: int, address: str | None = None, **kwargs: Any) -> Any:
        return super().listen(port, address=LOOPBACK_HOST, **kwargs)


class _LoopbackBridge(zmqserver.ZMQWebSocketBridge):
    """meshcat's bridge, serving its page and websocket on 127.0.0.1 only."""

    def make_app(self) -> tornado.web.Application:
        return _LoopbackApplication(
            [
                (
                    r"/static/(.*)",
                    zmqserver.StaticFileHandlerNoCache,
                    {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML},
                ),
                (r"/", zmqserver.WebSocketHandler, {"bridge": self}),
            ]
        )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the server; returns when terminated or orphaned."""
    parser = argparse.ArgumentParser(description="oscar_kit's loopback meshcat server")
    parser.add_argument("--parent-pid", type=int, default=None, help="exit when it is gone")
    parser.add_argument("--log", default=None, help="this server's log, removed if orphaned")
    args = parser.parse_args(argv)
    bridge = _LoopbackBridge(host=LOOPBACK_HOST)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    loop = tornado.ioloop.IOLoop.current()
    if args.parent_pid is not None:
        parent = args.parent_pid

        def check_parent() -> None:
            if os.getppid() != parent:  # reparented: the parent died without stopping us
                if args.log is not None:
                    Path(args.log).unlink(missing_ok=True)
                loop.stop()

        tornado.ioloop.PeriodicCallback(check_parent, _PARENT_CHECK_MS).start()
    with contextlib.suppress(KeyboardInterrupt):
        bridge.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
