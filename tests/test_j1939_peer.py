"""The emulator's J1939 node against a stack it does not share code with: PyPI's can-j1939
(import j1939), which owns its own python-can bus and threads, on python-can's virtual bus
and on a real SocketCAN vcan0. Its NAME decoder, its address claim, its TP.BAM and TP.CMDT
reassembly and its DM1 parser judge what the emulator sends.

The emulator runs on its virtual clock, one period per millisecond of wall time or slower,
so that the peer's wall-clock timeouts are never the shorter ones."""

import time
from pathlib import Path

import can
import cantools
import j1939  # can-j1939, of the test extra
import pytest

from epc_hil.codec import PlantCodec, load
from epc_hil.j1939.node import node_for
from epc_hil.plant.cases import initial_state
from epc_hil.plant.params import load_params
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.clock import VirtualClock
from epc_hil.runtime.loop import PeriodLoop
from epc_hil.scenarios.engine import ScenarioRun
from epc_hil.scenarios.format import parse_scenario
from epc_hil.solver import make_stepper

MATRIX = load()
DBC = cantools.database.load_file(str(Path(__file__).resolve().parents[1] / "dbc" / "epc.dbc"))
EPC = MATRIX.addresses["EPC"]
COIL_OPEN_SL_AND_BE = [{"at": 0.0, "apply": "valve.coil_open", "valve": "sl"},
                       {"at": 0.0, "apply": "valve.coil_open", "valve": "be"}]


def peer_name(identity: int, function: int = 3) -> "j1939.Name":
    """A NAME for can-j1939's CA; with function 3 (a transmission) it ranks above the
    actuator's function 49, with a function above 49 below it."""
    return j1939.Name(arbitrary_address_capable=False, industry_group=1, vehicle_system_instance=0,
                      vehicle_system=0, function=function, function_instance=0, ecu_instance=0,
                      manufacturer_code=0, identity_number=identity)


class Bench:
    """The emulator stepped by the test; can-j1939 on its own bus handle with its own threads."""

    def __init__(self, bus_kwargs: dict, events=()):
        scenario = parse_scenario({"name": "peer", "description": "d", "duration": 60.0, "events": list(events)},
                                  Path("peer.toml"))
        codec = PlantCodec(MATRIX)
        link = BusLink(lambda: can.Bus(**bus_kwargs), lambda t, text: None)
        stepper = make_stepper("realtime", load_params(), initial_state("engaged"))
        self.emulator = PeriodLoop(link, codec, stepper, VirtualClock(1e-3), scenario=ScenarioRun(scenario),
                                 j1939=node_for(codec, answers=True))
        self.node = self.emulator.j1939
        self.heard = []  # (pgn, sa, data) of every whole message can-j1939 passes up
        self.claims = []  # (sa, data) of the address claims on the bus, seen raw
        self.ecu = j1939.ElectronicControlUnit()
        self.ecu.subscribe(lambda priority, pgn, sa, timestamp, data: self.heard.append((pgn, sa, bytes(data))))
        self.ecu.connect(**bus_kwargs)
        self.tap = can.Bus(**bus_kwargs)
        self.ca = None

    def start_peer(self, address: int, name) -> None:
        self.ca = self.ecu.add_ca(controller_application=j1939.ControllerApplication(name, address))
        self.ca.start()

    def pump(self, seconds: float, until=lambda: False) -> None:
        """Step the emulator ``seconds`` of its clock, at most one period per wall millisecond."""
        for _ in range(round(seconds / 1e-3)):
            self.emulator.step()
            time.sleep(1e-3)
            while (msg := self.tap.recv(timeout=0)) is not None:
                if msg.is_extended_id and (msg.arbitration_id >> 8) & 0x3FF00 == 0xEE00:
                    self.claims.append((msg.arbitration_id & 0xFF, bytes(msg.data)))
            if until():
                return

    def wait_normal(self) -> None:
        """Until both have claimed their addresses and their hold-offs are over."""
        normal = lambda: (self.ca.state == j1939.ControllerApplication.State.NORMAL
                          and self.node.may_transmit(self.emulator.clock.deadline))
        self.pump(3.0, until=normal)
        assert normal()

    def close(self):
        self.emulator.close()
        self.ecu.disconnect()
        self.ecu.stop()
        self.tap.shutdown()


@pytest.fixture(params=["virtual", pytest.param("vcan", marks=pytest.mark.vcan)])
def bus_kwargs(request):
    if request.param == "virtual":
        return {"interface": "virtual", "channel": f"peer-{request.node.name}"}
    return {"interface": "socketcan", "channel": "vcan0"}


@pytest.fixture
def make_bench(bus_kwargs):
    made = []

    def make(events=()):
        made.append(Bench(bus_kwargs, events))
        return made[-1]

    yield make
    for b in made:
        b.close()


@pytest.fixture
def bench(make_bench):
    return make_bench()


@pytest.fixture
def faulty_bench(make_bench):
    """Two open coils from the start: two DTCs, so DM1 needs the transport."""
    return make_bench(COIL_OPEN_SL_AND_BE)


def test_name_claimed_first_decodes_field_by_field_in_can_j1939(bench):
    bench.pump(0.3)
    sa, data = bench.claims[0]
    name = j1939.Name(bytes=data)
    ours = MATRIX.j1939["EPC"].name
    assert sa == EPC
    assert (name.identity_number, name.manufacturer_code, name.ecu_instance, name.function_instance,
            name.function, name.vehicle_system, name.vehicle_system_instance, name.industry_group,
            bool(name.arbitrary_address_capable)) == (
        ours.identity_number, ours.manufacturer_code, ours.ecu_instance, ours.function_instance, ours.function,
        ours.vehicle_system, ours.vehicle_system_instance, ours.industry_group, ours.arbitrary_address_capable)


def test_can_j1939_ca_with_a_stronger_name_takes_the_address_and_the_emulator_cannot_claim(bench):
    bench.pump(0.4)
    bench.start_peer(EPC, peer_name(1))  # NAME far below the emulator's: it wins
    bench.pump(2.0, until=lambda: bench.node.lost)
    assert bench.node.lost and (0xFE, MATRIX.j1939["EPC"].name.data) in bench.claims
    silent_from = len(bench.heard)
    bench.pump(0.5)
    assert not [h for h in bench.heard[silent_from:] if h[1] == EPC]  # nothing more from 0x8C


def test_can_j1939_ca_with_a_weaker_name_loses_to_the_emulator(bench):
    bench.pump(0.4)
    bench.start_peer(EPC, peer_name(1, function=200))
    bench.pump(2.0, until=lambda: bench.ca.state == j1939.ControllerApplication.State.CANNOT_CLAIM)
    assert bench.ca.state == j1939.ControllerApplication.State.CANNOT_CLAIM
    assert bench.node.address == EPC and bench.node.counts["contentions_won"] >= 1


def test_two_dtcs_by_bam_are_reassembled_and_parsed_by_can_j1939(faulty_bench):
    bench = faulty_bench
    bench.start_peer(0x03, peer_name(0x0EC2))
    bench.wait_normal()
    parsed = []
    j1939.Dm1(bench.ca).subscribe(lambda sa, lamps, dtcs, ts: parsed.append((sa, lamps, dtcs)))
    bench.pump(1.5, until=lambda: parsed)
    sa, lamps, dtcs = parsed[0]
    assert sa == EPC and lamps["awl"] == 1 and lamps["rsl"] == 0
    assert sorted((d["spn"], d["fmi"], d["oc"]) for d in dtcs) == [(520200, 5, 1), (520203, 5, 1)]


def test_dm1_requested_by_can_j1939_comes_by_cmdt_to_the_requester(faulty_bench):
    bench = faulty_bench
    bench.start_peer(0x03, peer_name(0x0EC2))
    bench.wait_normal()
    bench.pump(0.5)  # past the first DM1 broadcast
    before = bench.node.transport.counts["delivered"]
    bench.heard.clear()
    bench.ca.send_request(0, 0xFECA, EPC)
    bench.pump(2.0, until=lambda: bench.node.transport.counts["delivered"] > before)
    dm1 = [data for pgn, sa, data in bench.heard if pgn == 0xFECA and sa == EPC]
    assert dm1 and len(dm1[0]) == 10 and bench.node.transport.counts["delivered"] == before + 1
    assert bench.node.transport.counts["timed_out"] == 0


def test_request_for_an_unsupported_pgn_is_nacked_to_can_j1939(bench):
    bench.start_peer(0x03, peer_name(0x0EC2))
    bench.wait_normal()
    bench.heard.clear()
    bench.ca.send_request(0, 0xFEE5, EPC)
    acks = lambda: [h for h in bench.heard if h[0] == 0xE800]
    bench.pump(0.5, until=acks)
    (pgn, sa, data), = acks()
    assert sa == EPC and data[0] == 1 and data[4] == 0x03 and int.from_bytes(data[5:8], "little") == 0xFEE5


def test_request_for_a_cyclic_pgn_from_can_j1939_is_answered_with_its_frame(bench):
    bench.start_peer(0x03, peer_name(0x0EC2))
    bench.wait_normal()
    supply = lambda: [h for h in bench.heard if h[0] == 0xFF23 and h[1] == EPC]
    bench.pump(0.2, until=supply)  # just after a cyclic EPC_Supply: the next one is 100 ms away
    bench.pump(0.01)
    bench.heard.clear()
    t0 = bench.emulator.clock.deadline
    bench.ca.send_request(0, 0xFF23, EPC)
    bench.pump(0.5, until=supply)
    assert supply() and bench.emulator.clock.deadline - t0 < 0.05
    (_, _, data), = supply()
    assert DBC.decode_message("EPC_Supply", data)["U_SUP"] == pytest.approx(24.0, abs=0.01)
    assert not [h for h in bench.heard if h[0] == 0xE800]  # no NACK


def test_commanded_address_from_can_j1939_by_bam_moves_the_emulator(bench):
    bench.start_peer(0xF9, peer_name(0x0EC3))
    bench.wait_normal()
    data = list(MATRIX.j1939["EPC"].name.data) + [0x90]
    bench.ca.send_pgn(0, 0xFE, 0xD8, 6, data)
    bench.pump(2.0, until=lambda: bench.node.address == 0x90)
    assert bench.node.address == 0x90 and (0x90, MATRIX.j1939["EPC"].name.data) in bench.claims
    bench.pump(0.5)
    assert any(sa == 0x90 for _, sa, _ in bench.heard)  # the application moved with it
