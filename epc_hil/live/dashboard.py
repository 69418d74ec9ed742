"""The web page's side in the loop's process: its server started, fed and obeyed.

The page and its JSON API are served by ``epc_hil.live.server`` in a process of its own, so
that answering a request never takes the loop's interpreter. What stays here is small:

- binding the listening socket, so that a port in use is refused before the run starts, and
  handing it over;
- ``send(data)``, a sink of ``feed.Publisher``: the snapshot's bytes, as the loop encoded them,
  into a pipe to the server, without waiting (a full pipe drops that one, counted); with every
  tenth, and whenever a fault came or went, the run's faults, its scenario's verdicts and the
  count of messages dropped so far, which the page shows;
- a thread asleep on the other pipe until the page asks for a change (pause, resume, reset,
  inject, clear), which it makes through the emulator's requests, done at the next period
  boundary in the loop's thread, and answers. A request without the token, from another
  origin or not in JSON never gets here: the server refuses it.
"""

import json
import os
import secrets
import socket
import subprocess
import sys
import threading
from http import HTTPStatus
from urllib.parse import unquote

from epc_hil.errors import ConfigError, EpcHilError
from epc_hil.live.feed import DEFAULT_RATE, encode
from epc_hil.live.server import DEFAULT_PORT, MAX_MESSAGE, RUN, SNAPSHOT, is_loopback

STATE_EVERY = 10  # snapshots between two updates of the run's faults and scenario
EVENTS = 50  # fault events the page lists
BOUNDARY_WAIT = 5.0  # s for the loop to reach a period boundary and make a change
NICE = 5  # the server's niceness above the loop's: serving is best effort


class Dashboard:
    """Serves the page for the run given to ``serve`` (``epc_hil.Emulator``: ``pause``,
    ``resume``, ``reset``, ``inject``, ``clear``, ``records``, ``ended``) with the snapshots
    given to ``send``, ``rate`` of them per second."""

    def __init__(self, address: tuple[str, int] = ("127.0.0.1", DEFAULT_PORT), token: str | None = None,
                 rate: float = DEFAULT_RATE):
        host, port = address
        self.token = None if is_loopback(host) else (token or secrets.token_urlsafe(24))
        self.run = self.progress = None
        self.dropped = 0  # messages the server's pipe did not take at once
        self._sent = self._records = 0
        self._closing = False
        try:
            listener = socket.create_server((host, port), family=socket.AF_INET6 if ":" in host else socket.AF_INET)
        except OSError as exc:
            raise ConfigError(f"--ui {host}:{port}: cannot serve there: {exc.strerror}") from None
        self.server_address = listener.getsockname()[:2]
        self._feed, feed = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._control, control = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        handed = (listener, feed, control)
        config = {"listen": listener.fileno(), "feed": feed.fileno(), "control": control.fileno(),
                  "token": self.token, "rate": rate}
        self.process = subprocess.Popen([sys.executable, "-m", "epc_hil.live.server"], stdin=subprocess.PIPE,
                                         pass_fds=[s.fileno() for s in handed])
        behind_the_loop(self.process.pid)
        with self.process.stdin as stdin:
            stdin.write(json.dumps(config).encode() + b"\n")
        for s in handed:
            s.close()
        self._thread = threading.Thread(target=self._obey, name="epc-hil ui changes", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host, port = self.server_address
        shown = f"[{host}]" if ":" in host else host
        return f"http://{shown}:{port}/" + (f"?token={self.token}" if self.token else "")

    def serve(self, run, progress=None) -> None:
        """Serve ``run`` from now on (the demo hands over from one run to the next);
        ``progress()`` gives its scenario's progress and verdicts, or None."""
        self.run, self.progress = run, progress
        self.publish()

    # -- to the server ------------------------------------------------------------------------

    def send(self, data: bytes) -> None:
        """A snapshot (``feed.Publisher``'s sink), and now and then the run's faults and scenario."""
        self._put(SNAPSHOT, data)
        self._sent += 1
        if self.run is not None:
            records = self.run.records
            if self._sent % STATE_EVERY == 0 or len(records) != self._records:
                self.publish(records)

    def publish(self, records=None) -> None:
        """The run's faults, fault events and scenario progress, now (also after a run, for
        the verdicts its end decided)."""
        if self.run is None:
            return
        records = list(self.run.records) if records is None else records
        self._records = len(records)
        self._put(RUN, encode({"dropped": self.dropped, "active_faults": active_faults(records),
                               "events": [_record(r) for r in records[-EVENTS:]],
                               "scenario": self.progress() if self.progress is not None else None}))

    def _put(self, kind: bytes, data: bytes) -> None:
        try:
            self._feed.sendmsg([kind, data], [], socket.MSG_DONTWAIT)
        except OSError:  # full (the server is behind), or the server has gone: this one only
            self.dropped += 1

    # -- from the server ----------------------------------------------------------------------

    def _obey(self) -> None:
        while True:
            try:
                raw = self._control.recv(MAX_MESSAGE)
            except OSError:
                raw = b""
            if not raw:
                break
            request = json.loads(raw)
            status, payload = answer(self.run, request["method"], request["path"], request["body"])
            try:
                self._control.send(encode({"id": request["id"], "status": status, "payload": payload}))
            except OSError:
                break
        if not self._closing:
            print(f"epc-hil: the page's server has stopped (exit {self.process.wait()}); the run goes on",
                  file=sys.stderr, flush=True)

    def close(self) -> None:
        """Stop the server (it has nothing to keep; it also ends by itself when this process
        ends and the pipes close)."""
        self._closing = True
        self.process.terminate()
        for pipe in (self._feed, self._control):
            try:
                pipe.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._thread.join()
        for pipe in (self._feed, self._control):
            pipe.close()
        self.process.wait()


def behind_the_loop(pid: int) -> None:
    """Process ``pid`` as ordinary, niced work, whatever this one runs as: a loop under SCHED_FIFO
    (--rt-priority, chrt) passes it on to the processes it starts, and a server at the loop's
    priority would take a core from it. Set at once, before the server has started a thread;
    its threads inherit it."""
    try:
        os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
        os.setpriority(os.PRIO_PROCESS, pid, min(19, os.getpriority(os.PRIO_PROCESS, 0) + NICE))
    except (AttributeError, OSError):  # no such scheduling here: nothing to leave
        pass


def answer(run, method: str, path: str, body: dict) -> tuple[int, dict]:
    """A change the page asks for, made through ``run``'s requests: the status and the answer."""
    if run is None or run.ended:
        return HTTPStatus.CONFLICT, {"error": "no run is going on: it has not started, or it has ended"}
    try:
        if method == "POST" and path in ("/api/pause", "/api/resume", "/api/reset"):
            getattr(run, path.rsplit("/", 1)[1])().result(timeout=BOUNDARY_WAIT)
            return HTTPStatus.OK, {"ok": True}
        if method == "POST" and path == "/api/faults":
            fault, params = body.get("fault"), body.get("params", {})
            if not isinstance(fault, str) or not isinstance(params, dict):
                raise ConfigError('expected {"fault": NAME, "params": {...}}')
            extra = {"duration": body["duration"]} if body.get("duration") is not None else {}
            return HTTPStatus.CREATED, {"id": run.inject(fault, **extra, **params)}
        if method == "DELETE" and path.startswith("/api/faults/"):
            cleared = run.clear(unquote(path.removeprefix("/api/faults/"))).result(timeout=BOUNDARY_WAIT)
            return (HTTPStatus.OK if cleared else HTTPStatus.NOT_FOUND), {"cleared": bool(cleared)}
    except EpcHilError as exc:  # a fault or a parameter the library refuses, said as in a scenario file
        return HTTPStatus.BAD_REQUEST, {"error": str(exc)}
    except TimeoutError:
        return HTTPStatus.SERVICE_UNAVAILABLE, {"error": f"the loop did not reach a period boundary within {BOUNDARY_WAIT:g} s"}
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
