"""Hardware-in-the-loop emulator of an electro-pneumatic clutch actuator on CAN.

The emulator as a library, in the manner of cantools' ``Tester``: an ECU under test on one
end of a CAN bus, the emulated actuator on the other, driven from a program or a test::

    import can
    from epc_hil import Emulator

    with Emulator(scenario="scenarios/pressure-sensor-fails.toml") as emulator:
        ecu_bus = can.Bus(interface="virtual", channel=emulator.channel)  # the ECU's end
        emulator.start()                      # real time, in a thread of its own
        ...                                   # the ECU under test commands the valves
        print(emulator.signals["p_ch"])       # the chamber pressure now, Pa
        emulator.inject("bus.drop", message="EPC_Chamber")
        assert emulator.outcome().passed      # the scenario's verdicts
        ecu_bus.shutdown()

``Emulator`` is documented in full in ``epc_hil.emulator``; the pytest plugin
(``epc_hil.pytest_plugin``) gives a test a running one as the fixture ``epc_emulator``.
Names are imported on first use, so that ``import epc_hil`` stays light.
"""

import importlib

__version__ = "0.1.0"

_WHERE = {
    "Emulator": "epc_hil.emulator",
    "Component": "epc_hil.runtime.hook",
    "SOLVERS": "epc_hil.solver",
    "Scenario": "epc_hil.scenarios.format",
    "load_scenario": "epc_hil.scenarios.format",
    "Outcome": "epc_hil.scenarios.report",
    "Verdict": "epc_hil.scenarios.verdicts",
    "FaultRecord": "epc_hil.scenarios.engine",
    "EpcHilError": "epc_hil.errors",
    "ConfigError": "epc_hil.errors",
    "PlantDomainError": "epc_hil.errors",
}

__all__ = ["__version__", *_WHERE]


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'epc_hil' has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name]), name)


def __dir__():
    return sorted(__all__)
