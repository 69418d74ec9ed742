"""The web page of a running emulator and its JSON API, served by a process of its own.

``python -m epc_hil.live.server`` is started by ``dashboard.Dashboard`` in the loop's process,
which hands it the listening socket it has bound and two pipes: one brings the snapshots the
loop has encoded (``feed.Publisher``) and the run's faults and scenario, the other takes the
changes the page asks for back to the loop's process, which makes them through the emulator's
requests and answers. Answering the page here, in another interpreter, never takes the loop's
interpreter lock, and this process runs as ordinary, niced work even when the loop has a
real-time priority (``dashboard.behind_the_loop``).

The standard library's ``ThreadingHTTPServer``: a handful of JSON endpoints and a few static
files need no framework. The page's plotting library, uPlot, ships inside the package
(``static/vendor/uplot``): nothing is fetched from the network at run time.

Reading endpoints are open. Endpoints that change the run (pause, resume, reset, faults)
take a JSON body, refuse a request from a page of another origin, and, when the server is
bound to anything but a loopback address, need the token printed at start, as Jupyter does
(``Authorization: token T``, or ``?token=T`` in the URL); without it they change nothing.
"""

import hmac
import ipaddress
import json
import mimetypes
import signal
import socket
import sys
import threading
import time
from collections import deque
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from epc_hil.errors import ConfigError
from epc_hil.live.feed import encode
from epc_hil.plant.state import INPUT_NAMES, VALVES
from epc_hil.scenarios.faults import FAULTS, REQUIRED

DEFAULT_PORT = 8470
STATIC = resources.files("epc_hil.live") / "static"
MAX_BODY = 64 * 1024  # bytes of a request body
MAX_MESSAGE = 1 << 20  # bytes of one message on either pipe
WINDOW = 30.0  # s of snapshots kept for a page that (re)connects
# The kinds of message on the pipe from the loop's process: the first byte.
SNAPSHOT, RUN = b"S", b"R"
REPLY_WAIT = 10.0  # s for the loop's process to answer a change (it waits 5 s for a boundary)
# The page's plots: name -> where it is in a snapshot.
COLUMNS = {"timestamp": ("timestamp",), "t": ("t",), "p_ch": ("signal", "p_ch"), "x_pst": ("signal", "x_pst"), "x_set": ("setpoint",),
           **{n: ("duty", n) for n in INPUT_NAMES}, **{f"i_{v}": ("signal", f"i_{v}") for v in VALVES},
           "lateness": ("loop", "lateness"), "execution": ("loop", "execution")}
ENDPOINTS = {
    "GET /": "the page",
    "GET /api": "this list, and whether changing the run needs a token",
    "GET /api/state": "the newest snapshot (docs/live.md), the active faults, the scenario's progress and verdicts",
    "GET /api/series?since=SEQ": "the plotted columns of the snapshots newer than SEQ (0: the last 30 s)",
    "GET /api/faults": "the fault library: each fault's group, description and parameters",
    "POST /api/pause": "hold the plant at the next period boundary (the bus goes on)",
    "POST /api/resume": "let the plant run again",
    "POST /api/reset": "a power cycle: the plant back to its start state",
    "POST /api/faults": 'inject a fault: {"fault": NAME, "params": {...}, "duration": S (optional)}; its id',
    "DELETE /api/faults/ID": "clear the active fault ID",
}


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` (HOST a name, an IPv4 address or [an IPv6 one]; default 127.0.0.1)."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") if sep else "127.0.0.1"
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 <= number <= 65535 or (sep and not host):
        raise ConfigError(f"--ui {text!r}: expected [HOST:]PORT, e.g. 8470 or 0.0.0.0:8470")
    return host, number


def is_loopback(host: str) -> bool:
    try:
        return all(ipaddress.ip_address(info[4][0]).is_loopback
                   for info in socket.getaddrinfo(host, None, type=socket.SOCK_STREAM))
    except (socket.gaierror, ValueError):
        return False


def fault_library() -> list[dict]:
    """Each fault kind with its parameters as the page builds its form from them."""
    return [{"name": k.name, "group": k.group, "doc": k.doc,
             "params": [{"name": n, "kind": p.kind, "unit": p.unit, "doc": p.describe(),
                         "required": p.default is REQUIRED,
                         "default": None if p.default is REQUIRED else p.default,
                         "choices": list(p.choices) or _choices(p.kind)}
                        for n, p in k.params.items()]}
            for k in FAULTS.values()]


def _choices(kind: str) -> list[str]:
    from epc_hil.plant.state import SIGNAL_NAMES

    return {"valve": list(VALVES), "signal": list(SIGNAL_NAMES)}.get(kind, [])


class Window:
    """The last ``WINDOW`` s of snapshots as they come from the loop's process, numbered, and the
    run's faults and scenario as last sent. The pipe's reader appends (the oldest falls out); a
    request copies (``deque.copy``, one step under this process's interpreter lock)."""

    def __init__(self, rate: float):
        self._snaps: deque[dict] = deque(maxlen=max(1, int(rate * WINDOW)))
        self._seq = 0
        self.run = {"dropped": 0, "active_faults": [], "events": [], "scenario": None}

    def add(self, snap: dict) -> None:
        self._seq += 1
        snap["seq"] = self._seq
        self._snaps.append(snap)

    def since(self, seq: int) -> list[dict]:
        """The snapshots newer than ``seq``, oldest first."""
        return [s for s in self._snaps.copy() if s["seq"] > seq]

    @property
    def latest(self) -> dict | None:
        snaps = self._snaps.copy()
        return snaps[-1] if snaps else None

    def state(self) -> dict:
        return {"snapshot": self.latest, **self.run}

    def series(self, since: int) -> dict:
        snaps = self.since(since)
        columns = {name: [_pick(s, path) for s in snaps] for name, path in COLUMNS.items()}
        return {"seq": snaps[-1]["seq"] if snaps else since, "columns": columns}


def receive(pipe: socket.socket, window: Window, server) -> None:
    """Fill ``window`` from the loop's process until it closes the pipe; then stop serving."""
    while True:
        try:
            message = pipe.recv(MAX_MESSAGE)
        except OSError:
            message = b""
        if not message:
            break
        kind, data = message[:1], json.loads(message[1:])
        if kind == SNAPSHOT:
            window.add(data)
        elif kind == RUN:
            window.run = data
    server.shutdown()


class Forward:
    """Takes a change to the loop's process and brings back its answer, one at a time."""

    def __init__(self, pipe: socket.socket):
        self._pipe, self._lock, self._id = pipe, threading.Lock(), 0

    def __call__(self, method: str, path: str, body: dict) -> tuple[int, dict]:
        with self._lock:
            self._id += 1
            deadline = time.monotonic() + REPLY_WAIT
            try:
                self._pipe.send(encode({"id": self._id, "method": method, "path": path, "body": body}))
                while True:  # an answer that came too late for an earlier change is passed over
                    self._pipe.settimeout(max(1e-3, deadline - time.monotonic()))
                    raw = self._pipe.recv(MAX_MESSAGE)
                    if not raw:
                        break
                    reply = json.loads(raw)
                    if reply["id"] == self._id:
                        return reply["status"], reply["payload"]
            except TimeoutError:
                return HTTPStatus.SERVICE_UNAVAILABLE, {"error": f"the emulator did not answer within {REPLY_WAIT:g} s"}
            except OSError:
                pass
        return HTTPStatus.SERVICE_UNAVAILABLE, {"error": "the emulator's process has gone"}


def _pick(snap: dict, path: tuple):
    value = snap
    for key in path:
        value = value.get(key) if isinstance(value, dict) else None
    return value


class _Handler(BaseHTTPRequestHandler):
    window: Window
    forward: Forward
    token: str | None
    protocol_version = "HTTP/1.1"
    server_version = "epc-hil"

    def log_message(self, format, *args):  # the run's stderr is the operator's, not an access log
        pass

    def do_GET(self):
        url = urlsplit(self.path)
        if url.path in ("/", "/index.html"):
            return self._file("index.html")
        if url.path.startswith("/static/"):
            return self._file(url.path.removeprefix("/static/"))
        if url.path == "/api":
            return self._json(HTTPStatus.OK, {"endpoints": ENDPOINTS, "token_required": self.token is not None})
        if url.path == "/api/state":
            return self._json(HTTPStatus.OK, self.window.state())
        if url.path == "/api/series":
            try:
                since = int(parse_qs(url.query).get("since", ["0"])[0])
            except ValueError:
                return self._json(HTTPStatus.BAD_REQUEST, {"error": "since: not an integer"})
            return self._json(HTTPStatus.OK, self.window.series(since))
        if url.path == "/api/faults":
            return self._json(HTTPStatus.OK, {"faults": fault_library()})
        self._json(HTTPStatus.NOT_FOUND, {"error": f"no endpoint GET {url.path} (GET /api lists them)"})

    def do_POST(self):
        self._change("POST")

    def do_DELETE(self):
        self._change("DELETE")

    def _change(self, method: str):
        url = urlsplit(self.path)
        refusal = self._refusal(url)
        try:
            body = self._body()
        except ValueError as exc:
            return self._json(HTTPStatus.BAD_REQUEST, {"error": str(exc)})
        if refusal is not None:
            return self._json(*refusal)  # changes nothing: the loop's process never hears of it
        self._json(*self.forward(method, url.path, body))

    def _refusal(self, url) -> tuple[int, dict] | None:
        """Why a request that would change the run may not (None: it may)."""
        token = self.token
        if token is not None:
            given = self.headers.get("Authorization", "").removeprefix("token ").strip()
            given = given or parse_qs(url.query).get("token", [""])[0]
            if not hmac.compare_digest(given.encode(), token.encode()):
                return HTTPStatus.FORBIDDEN, {"error": "this request changes the run: it needs the token "
                                              "printed at start (Authorization: token T, or ?token=T)"}
        origin = self.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc != self.headers.get("Host"):
            return HTTPStatus.FORBIDDEN, {"error": f"a page from {origin} may not change this run"}
        if self.headers.get_content_type() != "application/json":
            return HTTPStatus.UNSUPPORTED_MEDIA_TYPE, {"error": "send a JSON body (Content-Type: application/json)"}
        return None

    def _body(self) -> dict:
        length = int(self.headers.get("Content-Length") or 0)
        if length > MAX_BODY:
            raise ValueError(f"body of {length} bytes: at most {MAX_BODY}")
        raw = self.rfile.read(length) if length else b"{}"
        try:
            body = json.loads(raw or b"{}")
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"not JSON: {exc}") from None
        if not isinstance(body, dict):
            raise ValueError("the body must be a JSON object")
        return body

    def _file(self, name: str):
        target = STATIC.joinpath(*name.split("/"))
        if ".." in name.split("/") or not target.is_file():
            return self._json(HTTPStatus.NOT_FOUND, {"error": f"no file {name}"})
        data = target.read_bytes()
        kind = mimetypes.guess_type(name)[0] or "application/octet-stream"
        self._send(HTTPStatus.OK, data, kind + ("; charset=utf-8" if kind.startswith(("text/", "application/javascript")) else ""))

    def _json(self, status: int, payload: dict):
        self._send(status, encode(payload), "application/json")

    def _send(self, status: int, data: bytes, kind: str):
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(data)


def main() -> None:
    # Ctrl-C in the terminal reaches this process too: the loop's process handles it and
    # closes the pipes, which ends this one.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    config = json.loads(sys.stdin.readline())
    listener = socket.socket(fileno=config["listen"])
    window = Window(config["rate"])
    handler = type("Handler", (_Handler,), {"window": window, "token": config["token"],
                                            "forward": Forward(socket.socket(fileno=config["control"]))})
    server = ThreadingHTTPServer(listener.getsockname()[:2], handler, bind_and_activate=False)
    server.socket.close()
    server.socket, server.daemon_threads = listener, True
    threading.Thread(target=receive, args=(socket.socket(fileno=config["feed"]), window, server),
                     name="feed", daemon=True).start()
    server.serve_forever()


if __name__ == "__main__":
    main()
