"""The J1939 node in the emulator's period loop, on the virtual clock and python-can's virtual
bus: the address claim before any frame, the plant waiting for it, a Reset as a power cycle,
DM1 from the scenario's faults, and DTC expectations in scenario files."""

from pathlib import Path

import can
import cantools
import pytest

from epc_hil.codec import EcuCodec, PlantCodec, load
from epc_hil.errors import ConfigError
from epc_hil.j1939.node import BOOT_SILENCE, HOLD_OFF, is_network_frame, node_for
from epc_hil.plant.params import load_params
from epc_hil.plant.cases import initial_state
from epc_hil.solver import make_stepper
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.clock import VirtualClock
from epc_hil.runtime.loop import PeriodLoop
from epc_hil.scenarios.engine import ScenarioRun
from epc_hil.scenarios.format import parse_scenario

MATRIX = load()
DBC = cantools.database.load_file(str(Path(__file__).resolve().parents[1] / "dbc" / "epc.dbc"))
PERIOD = 1e-3


class Bench:
    def __init__(self, channel, events=(), expect=()):
        self.scenario = ScenarioRun(parse_scenario(
            {"name": "j", "description": "d", "duration": 10.0, "events": list(events), "expect": list(expect)},
            Path("j.toml")))
        codec = PlantCodec(MATRIX)
        link = BusLink(lambda: can.Bus(interface="virtual", channel=channel), lambda t, text: None)
        stepper = make_stepper("realtime", load_params(), initial_state("engaged"))
        self.emulator = PeriodLoop(link, codec, stepper, VirtualClock(PERIOD), scenario=self.scenario,
                                 j1939=node_for(codec, answers=True))
        self.host = EcuCodec(MATRIX)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.seen: list[tuple[float, can.Message]] = []  # (bus time of the period, frame)

    def run(self, seconds, send=()):
        for frame in send:
            self.bus.send(frame)
        for _ in range(round(seconds / PERIOD)):
            t = self.emulator.clock.deadline + PERIOD  # the boundary the next step serves
            self.emulator.step()
            while (msg := self.bus.recv(timeout=0)) is not None:
                self.seen.append((round(t, 6), msg))

    def close(self):
        self.emulator.close()
        self.bus.shutdown()


@pytest.fixture
def bench(request):
    b = Bench(request.node.name)
    yield b
    b.close()


def test_address_claim_first_then_the_application_staggered_after_the_hold_off(bench):
    bench.run(0.3)
    (t0, first), *rest = bench.seen
    assert first.arbitration_id == 0x18EEFF8C and bytes(first.data) == MATRIX.j1939["EPC"].name.data
    app = [(t, m) for t, m in rest if not is_network_frame(m)]
    assert app[0][0] - t0 == pytest.approx(HOLD_OFF)
    per_period = {}
    for t, m in app:
        per_period[t] = per_period.get(t, 0) + 1
    assert max(per_period.values()) == 1  # the start delays still keep one frame per period
    assert bench.emulator.stepper.t == pytest.approx(0.3 - HOLD_OFF, abs=2 * PERIOD)  # the plant waited


def request(pgn: int, destination: int) -> can.Message:
    return can.Message(arbitration_id=0x18EA0003 | destination << 8, is_extended_id=True, data=pgn.to_bytes(3, "little"))


def test_a_request_for_a_cyclic_pgn_is_answered_with_its_frame_at_once_sealed_in_sequence(bench):
    bench.run(0.5)
    for m in (m for _, m in bench.seen):
        bench.host.receive(m, 0.5)
    supply = [t for t, m in bench.seen if m.arbitration_id == 0x18FF238C]
    assert supply[-1] < 0.5 - 0.04  # the last cyclic frame some 50 ms back, the next some 50 ms on
    start = len(bench.seen)
    t_request = bench.emulator.clock.deadline + PERIOD
    bench.run(0.003, send=[request(0xFF23, 0x8C)])
    bench.run(0.003, send=[request(0xFF2E, 0xFF)])  # global: answered as well
    answers = [(t, m) for t, m in bench.seen[start:] if m.arbitration_id in (0x18FF238C, 0x18FF2E8C)]
    assert [(t - t_request, m.arbitration_id) for t, m in answers] == [
        pytest.approx((0.0, 0x18FF238C)), pytest.approx((0.003, 0x18FF2E8C))]
    assert not [m for _, m in bench.seen[start:] if m.arbitration_id & 0x3FFFF00 == 0x0E8FF00]  # no NACK
    before = bench.host.counts["ok"]
    for _, m in answers:
        bench.host.receive(m, 0.51)
    assert bench.host.counts["ok"] == before + 2  # E2E: each the next counter of its message
    assert DBC.decode_message("EPC_Supply", answers[0][1].data)["P_SUP"] == pytest.approx(9.5, abs=0.01)
    assert bench.emulator.j1939.counts["answered"] == 2 and bench.emulator.j1939.counts["nacks"] == 0


def test_reset_is_a_power_cycle_boot_silence_claim_counters_from_zero(bench):
    bench.run(0.5)
    t_reset = bench.emulator.clock.deadline + PERIOD
    bench.run(0.5, send=[bench.host.control_frame("Reset")])
    after = [(t, m) for t, m in bench.seen if t > t_reset]
    t_claim, claim = after[0]
    assert claim.arbitration_id == 0x18EEFF8C
    assert t_claim - t_reset == pytest.approx(BOOT_SILENCE, abs=2 * PERIOD)
    app = [(t, m) for t, m in after if not is_network_frame(m)]
    assert app[0][0] - t_claim == pytest.approx(HOLD_OFF, abs=PERIOD)
    firsts = {}
    for t, m in app:
        firsts.setdefault(bench.emulator.codec.message_of(m), m)
    counters = {name: m.data[1] & 0x0F for name, m in firsts.items()}
    assert set(counters) == set(MATRIX.messages) - {"EPC_ValveCmd", "EPC_Control"} and set(counters.values()) == {0}
    status = DBC.decode_message("EPC_Status", firsts["EPC_Status"].data)
    assert status["SimTime"] < 0.01 and status["RunState"] == "Running"
    assert bench.emulator.j1939.counts["power_cycles"] == 1


def test_a_fault_shows_in_dm1_at_once_and_clears_again(request):
    b = Bench(request.node.name, events=[{"id": "coil", "at": 0.2, "apply": "valve.coil_open", "valve": "sl",
                                          "duration": 0.3}])
    try:
        b.run(2.0)
    finally:
        b.close()
    dm1 = [(t, bytes(m.data)) for t, m in b.seen if m.arbitration_id == 0x18FECA8C]
    t_on = HOLD_OFF + 0.2  # on the bus's clock
    changes = [(t, d) for (t, d), (_, prev) in zip(dm1[1:], dm1) if d != prev]
    (t1, on), (t2, off) = changes
    assert t1 - t_on == pytest.approx(0.0, abs=2 * PERIOD) and on[2:6] == bytes([0x08, 0xF0, 0xE5, 0x01])
    assert t2 - t1 == pytest.approx(0.3, abs=2 * PERIOD) and off[2:6] == bytes(4)


def test_a_scenario_expectation_names_a_dtc_and_a_wrong_one_fails(request):
    expect = [{"name": "coil open", "after": "coil", "within": 1.0, "eventually": "dm1.520200.5 == 1"},
              {"name": "wrong FMI", "after": "coil", "within": 1.0, "eventually": "dm1.520200.6 == 1"},
              {"name": "one DTC", "never": "dm1.count > 1"}]
    b = Bench(request.node.name, events=[{"id": "coil", "at": 0.1, "apply": "valve.coil_open", "valve": "sl"}],
              expect=expect)
    try:
        b.run(1.5)
    finally:
        b.close()
    verdicts = {v.name: v for v in b.scenario.finish(b.emulator.stepper.t)}
    assert verdicts["coil open"].passed and verdicts["coil open"].t == pytest.approx(0.1, abs=2 * PERIOD)
    assert not verdicts["wrong FMI"].passed


def test_an_undefined_dtc_variable_is_refused_when_the_file_is_read():
    with pytest.raises(ConfigError, match="dm1.520200"):
        parse_scenario({"name": "x", "description": "d", "duration": 1.0,
                        "expect": [{"always": "dm1.520200 == 0"}]}, Path("x.toml"))
