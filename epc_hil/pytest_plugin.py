"""The pytest plugin: a running emulator for the tests of one's own ECU code.

Installed with the package (entry point ``pytest11``), it gives every test the fixture
``epc_emulator``: an ``epc_hil.Emulator`` on a private in-process python-can ``virtual``
channel, running on the real-time clock in a thread of its own from the start of the test to
its end. The ECU code under test opens ``epc_emulator.channel``; ``epc_emulator.signals``
holds the plant's latest values by name (SI units); faults are injected with
``epc_emulator.inject``; a scenario's verdicts are ``epc_emulator.outcome()``. Teardown stops
the emulator and closes its bus, logs and threads::

    @pytest.mark.epc_emulator(scenario="tests/fill.toml", dbc="my.dbc", mapping="my-mapping.toml")
    def test_my_ecu_fills_the_chamber(epc_emulator):
        run_my_ecu(channel=epc_emulator.channel, seconds=0.5)
        assert epc_emulator.signals["p_ch"] > 2e5
        assert epc_emulator.outcome().passed

The marker's keywords are ``Emulator``'s (``dbc``, ``mapping``, ``params``, ``scenario``,
``initial``, ``solver``, ``period``, ``log``, ...); the fixture ``epc_emulator_options``, which
a module or a ``conftest.py`` may override, gives defaults for them.
"""

import pytest

START_TIMEOUT = 120.0  # s: the first start compiles the plant when its cache is cold


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "epc_emulator(**options): keyword arguments of epc_hil.Emulator for the "
        "epc_emulator fixture (dbc, mapping, params, scenario, initial, solver, period, log)")


@pytest.fixture
def epc_emulator_options() -> dict:
    """Defaults for ``epc_emulator``'s ``Emulator`` keywords; override it to change them."""
    return {}


@pytest.fixture
def epc_emulator(request, epc_emulator_options):
    """A running emulator on a private virtual channel (``epc_emulator.channel``)."""
    from epc_hil.emulator import Emulator

    marker = request.node.get_closest_marker("epc_emulator")
    options = {**epc_emulator_options, **(marker.kwargs if marker else {})}
    if "bus" in options:
        raise pytest.UsageError("epc_emulator runs on a private virtual channel: it takes no 'bus'")
    emulator = Emulator(**options)
    try:
        emulator.start()
        # The test begins with the emulator on the bus, its compiled plant loaded.
        emulator.wait_until(lambda e: e.loop.cycles > 0, timeout=START_TIMEOUT)
        yield emulator
    finally:
        emulator.close()
