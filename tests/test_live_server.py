"""The page's JSON API over HTTP: what it reads from the loop, and who may change the run.

The server is a process of its own, fed by the loop's; the run behind it is a recorder of
requests here, so that each refusal can be seen to change nothing in the loop's process;
tests/test_live_browser.py drives a real emulator from a real browser."""

import argparse
import json
import os
import signal
import time
import urllib.request
from concurrent.futures import Future
from urllib.error import HTTPError

import pytest

from epc_hil.cli._live import LiveViews
from epc_hil.errors import ConfigError
from epc_hil.live.dashboard import Dashboard
from epc_hil.live.feed import Publisher
from epc_hil.live.server import parse_address
from epc_hil.scenarios.faults import FAULTS
from tests.test_runtime_loop import Bench, duties


class Recorder:
    """Takes the requests a run takes, and remembers them."""

    records: list = []
    scenario = None
    ended = False

    def __init__(self):
        self.calls = []

    def _done(self, name, result=None):
        self.calls.append(name)
        future = Future()
        future.set_result(result)
        return future

    def pause(self):
        return self._done("pause")

    def resume(self):
        return self._done("resume")

    def reset(self):
        return self._done("reset")

    def inject(self, fault, **params):
        if fault not in FAULTS:
            raise ConfigError(f"unknown fault {fault!r} (see epc-hil scenarios list --faults)")
        self.calls.append(("inject", fault, params))
        return f"{fault}#0"

    def clear(self, id):
        return self._done(("clear", id), id == "valve.stuck_open#0")


def call(url, method="GET", body=None, headers=None):
    headers = {"Content-Type": "application/json", **(headers or {})}
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, method=method, headers=headers)
    try:
        with urllib.request.urlopen(request, timeout=15) as response:
            return response.status, json.loads(response.read())
    except HTTPError as exc:
        return exc.code, json.loads(exc.read())


def series_until(base, seq, since=0):
    """/api/series once the server's process has taken in snapshot ``seq``."""
    deadline = time.monotonic() + 10
    while (series := call(base + f"/api/series?since={since}")[1])["seq"] < seq:
        assert time.monotonic() < deadline, f"the server has snapshot {series['seq']}, not {seq}"
        time.sleep(0.02)
    return series


@pytest.fixture
def served(request):
    bench = Bench(request.node.name)
    dashboards = []

    def serve(host="127.0.0.1"):
        """A dashboard for a recorder, fed with 0.2 s of the bench's snapshots at 100 per second."""
        run = Recorder()
        dashboard = Dashboard((host, 0), rate=100.0)
        dashboards.append(dashboard)
        dashboard.serve(run)
        bench.emulator.observers[:] = [Publisher([dashboard], rate=100.0)]
        bench.run(0.2, duties(md_sl=1.0))
        port = dashboard.server_address[1]
        return f"http://127.0.0.1:{port}", dashboard, run

    yield bench, serve
    for d in dashboards:
        d.close()
    bench.close()


def test_addresses_are_port_or_host_and_port():
    assert parse_address("8470") == ("127.0.0.1", 8470)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad in ("web", ":80", "host:99999"):
        with pytest.raises(ConfigError, match="--ui"):
            parse_address(bad)


def test_the_state_and_the_series_are_the_loops(served):
    bench, serve = served
    base, _, _ = serve()
    series = series_until(base, 20)
    columns = series["columns"]
    assert len(columns["t"]) == 20 and series["seq"] == 20  # 100 per second over 0.2 s
    assert columns["md_sl"] == [1.0] * 20 and columns["i_sl"][-1] > columns["i_sl"][0]
    status, state = call(base + "/api/state")
    assert status == 200 and state["snapshot"]["duty"]["md_sl"] == 1.0 and state["snapshot"]["seq"] == 20
    assert state["snapshot"]["signal"]["p_ch"] == pytest.approx(bench.emulator.signals[4], rel=0.05)
    assert state["active_faults"] == [] and state["scenario"] is None
    bench.run(0.05, duties(md_sl=1.0))
    newer = series_until(base, 25, since=series["seq"])
    assert len(newer["columns"]["t"]) == 5 and newer["columns"]["t"][0] > columns["t"][-1]
    _, library = call(base + "/api/faults")
    assert {f["name"] for f in library["faults"]} == set(FAULTS)
    stuck = next(f for f in library["faults"] if f["name"] == "valve.stuck_at")
    assert [p["name"] for p in stuck["params"]] == ["valve", "stroke"]
    assert stuck["params"][0]["choices"] == ["sl", "bl", "se", "be"]


def test_the_page_and_its_plotting_library_come_from_the_package(served):
    _, serve = served
    base, _, _ = serve()
    with urllib.request.urlopen(base + "/", timeout=15) as r:
        page = r.read().decode()
    assert "/static/vendor/uplot/uPlot.iife.min.js" in page and "http" not in page.replace("http-equiv", "")
    with urllib.request.urlopen(base + "/static/vendor/uplot/uPlot.iife.min.js", timeout=15) as r:
        assert r.read().startswith(b"/*! https://github.com/leeoniya/uPlot (v1.6.32)")
    assert call(base + "/static/../server.py")[0] == 404


def test_on_loopback_the_run_is_changed_without_a_token(served):
    _, serve = served
    base, dashboard, run = serve()
    assert dashboard.token is None and dashboard.url.endswith(":%d/" % dashboard.server_address[1])
    assert call(base + "/api/pause", "POST", {}) == (200, {"ok": True})
    assert call(base + "/api/faults", "POST", {"fault": "valve.stuck_open", "params": {"valve": "sl"}}) == \
        (201, {"id": "valve.stuck_open#0"})
    assert call(base + "/api/faults/valve.stuck_open%230", "DELETE") == (200, {"cleared": True})
    assert run.calls == ["pause", ("inject", "valve.stuck_open", {"valve": "sl"}), ("clear", "valve.stuck_open#0")]


def test_a_bad_fault_is_one_line_and_changes_nothing(served):
    _, serve = served
    base, _, run = serve()
    status, body = call(base + "/api/faults", "POST", {"fault": "valve.melted", "params": {}})
    assert status == 400 and body["error"].startswith("unknown fault 'valve.melted'")
    assert call(base + "/api/faults", "POST", {"fault": 3})[0] == 400
    assert run.calls == []


def test_elsewhere_every_change_needs_the_token_printed_at_start(served):
    _, serve = served
    base, dashboard, run = serve("0.0.0.0")
    assert dashboard.token and dashboard.url.endswith(f"/?token={dashboard.token}")
    assert call(base + "/api/state")[0] == 200  # reading needs none
    for path, method, body in (("/api/pause", "POST", {}), ("/api/reset", "POST", {}),
                               ("/api/faults", "POST", {"fault": "valve.stuck_open", "params": {"valve": "sl"}}),
                               ("/api/faults/x", "DELETE", None)):
        status, answer = call(base + path, method, body)
        assert status == 403 and "token" in answer["error"]
        assert call(base + path, method, body, {"Authorization": "token wrong"})[0] == 403
    assert run.calls == []
    assert call(base + "/api/pause", "POST", {}, {"Authorization": f"token {dashboard.token}"})[0] == 200
    assert call(base + f"/api/resume?token={dashboard.token}", "POST", {})[0] == 200
    assert run.calls == ["pause", "resume"]


def test_a_page_of_another_origin_or_a_form_post_changes_nothing(served):
    _, serve = served
    base, _, run = serve()
    assert call(base + "/api/reset", "POST", {}, {"Origin": "http://evil.example"})[0] == 403
    assert call(base + "/api/reset", "POST", {}, {"Content-Type": "application/x-www-form-urlencoded"})[0] == 415
    assert run.calls == []


def test_a_port_in_use_is_refused_before_the_run(served):
    _, serve = served
    _, dashboard, _ = serve()
    port = dashboard.server_address[1]
    with pytest.raises(ConfigError, match=f"--ui 127.0.0.1:{port}: cannot serve there"):
        Dashboard(("127.0.0.1", port))


def test_a_run_that_has_ended_takes_no_more_changes(served):
    _, serve = served
    base, _, run = serve()
    run.ended = True
    status, body = call(base + "/api/pause", "POST", {})
    assert status == 409 and "no run is going on" in body["error"]
    assert run.calls == [] and call(base + "/api/state")[0] == 200


def test_the_server_runs_behind_the_loop_even_when_the_loop_is_real_time():
    """A loop under SCHED_FIFO (--rt-priority, chrt) passes its policy on to the processes it
    starts: the server leaves it, and is niced (+5), so that it never takes a core from the loop."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        fifo = True
    except PermissionError:  # not root: the server inherits ordinary scheduling, and is niced still
        fifo = False
    try:
        dashboard = Dashboard(("127.0.0.1", 0))
    finally:
        if fifo:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    try:
        pid = dashboard.process.pid
        assert os.sched_getscheduler(pid) == os.SCHED_OTHER
        assert os.getpriority(os.PRIO_PROCESS, pid) == os.getpriority(os.PRIO_PROCESS, 0) + 5
    finally:
        dashboard.close()


def test_snapshots_the_server_could_not_take_are_on_the_page_and_in_the_run_summary(served):
    """A server that does not read (stopped here) fills its pipe: the loop's process drops and
    counts what does not fit, and the count reaches /api/state once the server reads again."""
    bench, serve = served
    base, dashboard, _ = serve()
    assert call(base + "/api/state")[1]["dropped"] == 0
    os.kill(dashboard.process.pid, signal.SIGSTOP)
    try:
        for _ in range(100_000):
            dashboard.send(b'{"filler": "' + b"x" * 4000 + b'"}')
            if dashboard.dropped >= 3:
                break
    finally:
        os.kill(dashboard.process.pid, signal.SIGCONT)
    assert dashboard.dropped >= 3
    # Until the server has drained its pipe, a publication may be dropped too (and counted).
    deadline = time.monotonic() + 10
    while (state := call(base + "/api/state")[1])["dropped"] != dashboard.dropped:
        assert time.monotonic() < deadline, (state["dropped"], dashboard.dropped)
        dashboard.publish()
        time.sleep(0.05)
    dropped = state["dropped"]
    views = LiveViews(argparse.Namespace(stream=None, ui="127.0.0.1:0", stream_rate=100.0))
    try:
        assert views.summary() == "live views: page updates dropped 0"
        views.dashboard.dropped = dropped
        assert views.summary() == f"live views: page updates dropped {dropped}"
    finally:
        views.dashboard.close()
