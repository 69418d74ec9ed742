"""The web page of a running emulator and its JSON API, served from a thread of its own.

The standard library's ``ThreadingHTTPServer``: a handful of JSON endpoints and a few static
files need no framework, and a dependency would not take away the one real cost, the
interpreter time the server's thread takes from the loop's (see docs/live.md). The page's
plotting library, uPlot, ships inside the package (``static/vendor/uplot``): nothing is
fetched from the network at run time.

Reading endpoints are open. Endpoints that change the run (pause, resume, reset, faults)
take a JSON body, refuse a request from a page of another origin, and, when the server is
bound to anything but a loopback address, need the token printed at start, as Jupyter does
(``Authorization: token T``, or ``?token=T`` in the URL); without it they change nothing.
"""

import hmac
import ipaddress
import json
import math
import mimetypes
import secrets
import socket
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, unquote, urlsplit

from epc_hil.errors import ConfigError, EpcHilError
from epc_hil.plant.state import INPUT_NAMES, VALVES
from epc_hil.scenarios.faults import FAULTS, REQUIRED

DEFAULT_PORT = 8470
STATIC = resources.files("epc_hil.live") / "static"
MAX_BODY = 64 * 1024  # bytes of a request body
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


class Dashboard:
    """Serves the page for ``run`` (``epc_hil.Emulator``: ``pause``, ``resume``, ``reset``,
    ``inject``, ``clear``, ``records``, ``scenario``) with the snapshots of ``feed``
    (``epc_hil.live.feed.Feed``). Binding happens here, so that a port in use is refused
    before the run starts; ``serve`` serves from a daemon thread."""

    def __init__(self, feed, address: tuple[str, int] = ("127.0.0.1", DEFAULT_PORT), token: str | None = None):
        self.feed, self.run, self.progress = feed, None, None
        host, port = address
        self.token = None if is_loopback(host) else (token or secrets.token_urlsafe(24))
        handler = type("Handler", (_Handler,), {"dashboard": self})
        server_class = _Server6 if ":" in host else ThreadingHTTPServer
        try:
            self.server = server_class((host, port), handler)
        except OSError as exc:
            raise ConfigError(f"--ui {host}:{port}: cannot serve there: {exc.strerror}") from None
        self.server.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self.server.server_address[:2]
        shown = f"[{host}]" if ":" in host else host
        return f"http://{shown}:{port}/" + (f"?token={self.token}" if self.token else "")

    def serve(self, run, progress=None) -> None:
        """Serve ``run`` (from now on: the demo hands over from one run to the next);
        ``progress()`` gives its scenario's progress and verdicts, or None."""
        self.run, self.progress = run, progress
        if self._thread is None:
            self._thread = threading.Thread(target=self.server.serve_forever, name="epc-hil ui", daemon=True)
            self._thread.start()

    def close(self) -> None:
        if self._thread is not None:
            self.server.shutdown()
        self.server.server_close()

    # -- what the endpoints answer ------------------------------------------------------------

    def state(self) -> dict:
        run = self.run
        records = list(getattr(run, "records", []))
        return {"snapshot": self.feed.latest, "active_faults": active_faults(records),
                "events": [_record(r) for r in records[-50:]],
                "scenario": self.progress() if self.progress is not None else None}

    def series(self, since: int) -> dict:
        snaps = self.feed.since(since)
        columns = {name: [_pick(s, path) for s in snaps] for name, path in COLUMNS.items()}
        return {"seq": snaps[-1]["seq"] if snaps else since, "columns": columns}

    def change(self, method: str, path: str, body: dict) -> tuple[int, dict]:
        run = self.run
        if method == "POST" and path in ("/api/pause", "/api/resume", "/api/reset"):
            getattr(run, path.rsplit("/", 1)[1])().result(timeout=5.0)
            return HTTPStatus.OK, {"ok": True}
        if method == "POST" and path == "/api/faults":
            fault, params = body.get("fault"), body.get("params", {})
            if not isinstance(fault, str) or not isinstance(params, dict):
                raise ConfigError('expected {"fault": NAME, "params": {...}}')
            extra = {"duration": body["duration"]} if body.get("duration") is not None else {}
            return HTTPStatus.CREATED, {"id": run.inject(fault, **extra, **params)}
        if method == "DELETE" and path.startswith("/api/faults/"):
            cleared = run.clear(unquote(path.removeprefix("/api/faults/"))).result(timeout=5.0)
            return (HTTPStatus.OK if cleared else HTTPStatus.NOT_FOUND), {"cleared": bool(cleared)}
        return HTTPStatus.NOT_FOUND, {"error": f"no endpoint {method} {path} (GET /api lists them)"}


def scenario_progress(emulator) -> dict | None:
    """A scenario's name, how far it has run (0..1) and each expectation's verdict as decided
    so far (``passed`` None while open); None without a scenario."""
    scenario = emulator.scenario
    if scenario is None:
        return None
    verdicts = [{"name": name, "passed": None if v is None else v.passed, "detail": "" if v is None else v.detail}
                for name, v in emulator.decided()]
    return {"name": scenario.name, "description": scenario.description, "duration": scenario.duration,
            "progress": min(1.0, emulator.t / scenario.duration), "verdicts": verdicts}


def active_faults(records) -> list[dict]:
    """The faults applied and neither cleared nor run out, from the run's records."""
    active = {}
    for r in records:
        if r.action == "apply":
            active[r.id] = _record(r)
        else:
            active.pop(r.id, None)
    return list(active.values())


def _record(r) -> dict:
    return {"t": r.t, "action": r.action, "id": r.id, "fault": r.fault, "params": r.params, "cause": r.cause}


def _pick(snap: dict, path: tuple):
    value = snap
    for key in path:
        value = value.get(key) if isinstance(value, dict) else None
    return value


class _Server6(ThreadingHTTPServer):
    address_family = socket.AF_INET6


class _Handler(BaseHTTPRequestHandler):
    dashboard: Dashboard
    protocol_version = "HTTP/1.1"
    server_version = "epc-hil"

    def log_message(self, format, *args):  # the run's stderr is the operator's, not an access log
        pass

    def do_GET(self):
        url = urlsplit(self.path)
        d = self.dashboard
        if url.path in ("/", "/index.html"):
            return self._file("index.html")
        if url.path.startswith("/static/"):
            return self._file(url.path.removeprefix("/static/"))
        if url.path == "/api":
            return self._json(HTTPStatus.OK, {"endpoints": ENDPOINTS, "token_required": d.token is not None})
        if url.path == "/api/state":
            return self._json(HTTPStatus.OK, d.state())
        if url.path == "/api/series":
            try:
                since = int(parse_qs(url.query).get("since", ["0"])[0])
            except ValueError:
                return self._json(HTTPStatus.BAD_REQUEST, {"error": "since: not an integer"})
            return self._json(HTTPStatus.OK, d.series(since))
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
            return self._json(*refusal)
        run = self.dashboard.run
        if run is None or run.ended:
            return self._json(HTTPStatus.CONFLICT, {"error": "no run is going on: it has not started, or it has ended"})
        try:
            self._json(*self.dashboard.change(method, url.path, body))
        except EpcHilError as exc:  # a fault or a parameter the library refuses, said as in a scenario file
            self._json(HTTPStatus.BAD_REQUEST, {"error": str(exc)})
        except TimeoutError:
            self._json(HTTPStatus.SERVICE_UNAVAILABLE, {"error": "the loop did not reach a period boundary within 5 s"})

    def _refusal(self, url) -> tuple[int, dict] | None:
        """Why a request that would change the run may not (None: it may)."""
        token = self.dashboard.token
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
        try:
            data = json.dumps(payload, separators=(",", ":"), allow_nan=False, default=_plain)
        except ValueError:  # JSON has no NaN nor infinity: null instead (rare; only then the walk)
            data = json.dumps(_finite(payload), separators=(",", ":"), default=_plain)
        self._send(status, data.encode(), "application/json")

    def _send(self, status: int, data: bytes, kind: str):
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(data)


def _plain(value):
    """What json cannot write by itself: numpy scalars as numbers, anything else as text."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return str(value)


def _finite(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value
