"""The emulator's J1939 node against the Linux kernel's own J1939 stack (can-j1939.ko, which
scripts/vcan-run loads), on vcan0: the kernel reassembles the emulator's TP.BAM, and, as the
requester at 0x03, answers the emulator's TP.CMDT with its own CTS and end-of-message ack.

What decides whether a kernel J1939 socket hears anything: one that is not promiscuous gets
broadcast PGNs (DM1 is one) only with SO_BROADCAST, and drops them silently otherwise; with
SO_J1939_PROMISC it hears everything. The vcan0 MTU (2060, CAN XL) does not matter.
"""

import socket
import time
from pathlib import Path

import can
import pytest

from epc_hil.codec import PlantCodec, load
from epc_hil.j1939.node import node_for
from epc_hil.plant.params import load_params
from epc_hil.plant.cases import initial_state
from epc_hil.solver import make_stepper
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.clock import VirtualClock
from epc_hil.runtime.loop import PeriodLoop
from epc_hil.scenarios.engine import ScenarioRun
from epc_hil.scenarios.format import parse_scenario

pytestmark = pytest.mark.vcan

SOL_CAN_J1939 = 107  # SOL_CAN_BASE + CAN_J1939; Python's socket module lacks the name
SO_J1939_PROMISC = 2
NO_NAME, NO_PGN, NO_ADDR = 0, 0x40000, 0xFF
MATRIX = load()
EPC = MATRIX.addresses["EPC"]
TWO_OPEN_COILS = [{"at": 0.0, "apply": "valve.coil_open", "valve": "sl"},
                  {"at": 0.0, "apply": "valve.coil_open", "valve": "be"}]
DM1_TWO = bytes([0x04, 0xFF, 0x08, 0xF0, 0xE5, 0x01, 0x0B, 0xF0, 0xE5, 0x01])


def j1939_socket(address=NO_ADDR, promisc=False, broadcast=True):
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_DGRAM, socket.CAN_J1939)
    except OSError as exc:
        pytest.fail(f"no kernel J1939 sockets ({exc}): scripts/vcan-run loads can-j1939.ko", pytrace=False)
    if promisc:
        s.setsockopt(SOL_CAN_J1939, SO_J1939_PROMISC, 1)  # traffic to other addresses too
    if broadcast:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)  # else no broadcast PGN arrives
    s.bind(("vcan0", NO_NAME, NO_PGN, address))
    s.setblocking(False)
    return s


@pytest.fixture
def emulator(vcan_channel):
    scenario = parse_scenario({"name": "k", "description": "d", "duration": 60.0, "events": TWO_OPEN_COILS},
                              Path("k.toml"))
    codec = PlantCodec(MATRIX)
    e = PeriodLoop(BusLink(lambda: can.Bus(interface="socketcan", channel=vcan_channel), lambda t, text: None),
                 codec, make_stepper("realtime", load_params(), initial_state("engaged")), VirtualClock(1e-3),
                 scenario=ScenarioRun(scenario), j1939=node_for(codec))
    yield e
    e.close()


def pump(emulator, sock, seconds, until):
    """Step the emulator, paced at 1 ms of wall time a period at least; collect what ``sock``
    gets as (data, (ifname, name, pgn, source))."""
    got = []
    for _ in range(round(seconds / 1e-3)):
        emulator.step()
        time.sleep(1e-3)
        while True:
            try:
                got.append(sock.recvfrom(1785))
            except BlockingIOError:
                break
        if until(got):
            break
    return got


def test_kernel_reassembles_the_address_claim_and_the_dm1_bam(emulator):
    sock = j1939_socket(promisc=True)
    try:
        got = pump(emulator, sock, 3.0, until=lambda g: any(a[2] == 0xFECA for _, a in g))
    finally:
        sock.close()
    name = MATRIX.j1939["EPC"].name
    claims = [(data, a) for data, a in got if a[2] == 0xEE00]
    # the kernel keeps the NAME of each address claimed and gives it with every message
    assert claims[0] == (name.data, ("vcan0", name.value, 0xEE00, EPC))
    dm1 = [data for data, a in got if a[2] == 0xFECA and a[3] == EPC]
    assert dm1 == [DM1_TWO]  # 10 bytes: the kernel took TP.CM and both TP.DT


def test_kernel_requester_gets_dm1_by_cmdt_and_acknowledges_it(emulator):
    sock = j1939_socket(address=0x03, broadcast=False)  # what comes, comes to 0x03
    try:
        # until the first DM1 with both DTCs has gone by BAM
        node = emulator.j1939
        pump(emulator, sock, 3.0, until=lambda g: len(node.dm1_sent) == 2 and not node.transport.busy)
        delivered = emulator.j1939.transport.counts["delivered"]
        sock.sendto(bytes([0xCA, 0xFE, 0x00]), ("vcan0", NO_NAME, 0xEA00, EPC))  # Request for DM1
        # until the kernel's end-of-message ack has reached the emulator
        got = pump(emulator, sock, 3.0, until=lambda g: node.transport.counts["delivered"] > delivered)
    finally:
        sock.close()
    # (the kernel leaves the interface name empty on a message it reassembled from a CMDT)
    assert (DM1_TWO, (MATRIX.j1939["EPC"].name.value, 0xFECA, EPC)) in [(d, a[1:]) for d, a in got]
    counts = emulator.j1939.transport.counts
    assert counts["delivered"] == delivered + 1 and counts["timed_out"] == 0 and counts["aborted"] == 0
