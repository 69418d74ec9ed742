"""The web page in a real browser (headless Chromium): ``epc-hil run --ui`` as a user starts
it, the values moving, pause and run, a fault injected and the plant reacting, a bad
parameter refused, the fault cleared; and on a non-loopback address nothing changes without
the token."""

import re
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.slow]
URL = re.compile(r"the page: (http://\S+)")


@pytest.fixture
def emulator_ui(request):
    """``epc-hil run --ui ADDRESS`` on a private virtual channel, no ECU: its page's URL."""
    procs = []

    def start(address):
        proc = subprocess.Popen(
            [sys.executable, "-m", "epc_hil", "run", "-i", "virtual", "-c", request.node.name,
             "--duration", "120s", "--ui", address, "--status-every", "60s"],
            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        procs.append(proc)
        deadline = time.monotonic() + 60
        for line in proc.stderr:
            if match := URL.search(line):
                return match.group(1).replace("0.0.0.0", "127.0.0.1")
            if time.monotonic() > deadline:
                break
        pytest.fail(f"epc-hil run --ui printed no page address (exit {proc.poll()})")

    yield start
    for proc in procs:
        proc.terminate()
        proc.wait(timeout=20)


def number(page, selector) -> float:
    return float(page.inner_text(selector))


def wait_for(condition, timeout=15.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"in the page, {what} did not happen within {timeout:g} s")
        time.sleep(0.1)


def test_the_page_shows_the_run_and_drives_it(chromium, emulator_ui):
    page = chromium.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(emulator_ui("127.0.0.1:0"))
    page.wait_for_function("document.getElementById('run-state').textContent === 'Running'", timeout=30_000)
    # The values move: simulated time and cycles go on, the plots fill.
    t0, cycles0 = number(page, "#sim-time"), number(page, "#cycles")
    wait_for(lambda: number(page, "#sim-time") > t0 + 0.5 and number(page, "#cycles") > cycles0, what="time moving")
    assert page.evaluate("data.timestamp.length") > 10
    p_rest = number(page, "#p-ch")
    assert p_rest == pytest.approx(1.0, abs=0.05)  # bar: no ECU, the chamber at ambient

    page.click("#pause")
    wait_for(lambda: page.inner_text("#run-state") == "Paused", what="Paused")
    held = number(page, "#sim-time")
    time.sleep(1.0)
    assert number(page, "#sim-time") == held
    page.click("#resume")
    wait_for(lambda: page.inner_text("#run-state") == "Running" and number(page, "#sim-time") > held, what="Running again")

    # A power stage shorted: the coil sees the supply whatever the (absent) command says, the
    # small load valve opens and the chamber fills.
    page.select_option("#fault-kind", "valve.power_stage")
    page.select_option("#fault-params select[name=valve]", "sl")
    page.select_option("#fault-params select[name=mode]", "shorted")
    page.click("#inject")
    wait_for(lambda: "valve.power_stage" in page.inner_text("#active-faults"), what="the fault listed")
    wait_for(lambda: number(page, "#p-ch") > p_rest + 1.0, what="the chamber filling")
    assert page.evaluate("Math.max(...data.i_sl.slice(-10))") > 1.0  # A, the plotted current
    assert page.evaluate("data.i_bl.at(-1)") == 0.0

    # A parameter out of its range is refused as a scenario file's would be; nothing is added.
    page.select_option("#fault-kind", "valve.stuck_at")
    page.fill("#fault-params input[name=stroke]", "-0.001")
    page.click("#inject")
    wait_for(lambda: "outside" in page.inner_text("#message"), what="the refusal")
    assert page.inner_text("#active-faults").count("Clear") == 1

    page.click("#active-faults button.clear")
    wait_for(lambda: page.inner_text("#active-faults").strip() == "", what="the fault cleared")
    wait_for(lambda: "clear valve.power_stage" in page.inner_text("#events"), what="the clear event")
    assert errors == []
    page.close()


def test_on_another_address_nothing_changes_without_the_token(chromium, emulator_ui):
    url = emulator_ui("0.0.0.0:0")
    assert "?token=" in url
    page = chromium.new_page()
    page.goto(url.split("?")[0])  # the address without its token
    page.wait_for_function("document.getElementById('run-state').textContent === 'Running'", timeout=30_000)
    page.click("#pause")
    wait_for(lambda: "token" in page.inner_text("#message"), what="the refusal")
    time.sleep(0.8)
    assert page.inner_text("#run-state") == "Running"
    page.goto(url)  # with it
    page.wait_for_function("document.getElementById('run-state').textContent === 'Running'", timeout=30_000)
    page.click("#pause")
    wait_for(lambda: page.inner_text("#run-state") == "Paused", what="Paused with the token")
    page.close()


def test_the_demo_shows_the_set_point_the_scenario_and_its_verdicts(chromium, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "epc_hil", "demo", "--ui", "127.0.0.1:0", "--shifts", "1",
                             "--plot", str(tmp_path / "demo.png")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = next((m.group(1) for line in proc.stdout if (m := URL.search(line))), None)
        assert url, f"epc-hil demo --ui printed no page address (exit {proc.poll()})"
        page = chromium.new_page()
        page.goto(url)
        wait_for(lambda: page.evaluate("(data.x_set || []).some((v) => v !== null)"), 60, "a set-point plotted")
        wait_for(lambda: page.is_visible("#scenario"), 60, "the scenario shown")
        assert page.inner_text("#scenario-name") == "pressure-sensor-fails"
        wait_for(lambda: "PASS" in page.inner_text("#verdicts"), 60, "a verdict decided")
        assert "FAIL" not in page.inner_text("#verdicts")
        for line in proc.stdout:  # the demo over, the page stays
            if "the page stays at" in line:
                break
        wait_for(lambda: "no new data" in page.inner_text("#run-state"), 10, "the page saying the run ended")
        page.click("#pause")
        wait_for(lambda: "no run is going on" in page.inner_text("#message"), 10, "the refusal")
    finally:
        proc.send_signal(subprocess.signal.SIGINT)
        assert proc.wait(timeout=20) == 0
