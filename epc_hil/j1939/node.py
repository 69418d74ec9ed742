"""One J1939 controller application on the bus: network management (J1939-81), requests and
acknowledgements (J1939-21), diagnostics (J1939-73) and the transport under them.

``J1939Node`` is driven by its owner's period: ``receive(msg, t)`` for every frame (True when
it was a network-management, request, acknowledgement, transport or diagnostic frame, which
the application codec need not see), ``frames_due(t)`` once per period for what it sends, and
``may_transmit(t)``, which the owner asks before sending any frame of its own: not before the
address is claimed, and never after it was lost. A request for one of the owner's own PGNs
(``answers``) is the owner's to answer: ``pop_asked()`` gives those asked since the last call.
Times are the owner's clock, so runs on the virtual clock repeat exactly. See docs/can.md, "Network management" and "Diagnostics".
"""

from dataclasses import dataclass, field

import can

from epc_hil.j1939.dtc import Dtc, DtcTable, Memory, decode_dm
from epc_hil.j1939.name import Name
from epc_hil.j1939.transport import GLOBAL, TP_CM, TP_DT, Transport

PGN_REQUEST = 0xEA00  # 59904
PGN_ACK = 0xE800  # 59392
PGN_ADDRESS_CLAIMED = 0xEE00  # 60928
PGN_COMMANDED_ADDRESS = 0xFED8  # 65240
PGN_DM1, PGN_DM2, PGN_DM3, PGN_DM11 = 0xFECA, 0xFECB, 0xFECC, 0xFED3
NULL = 0xFE  # the source address of Cannot Claim
ACK, NACK = 0, 1  # control bytes of the acknowledgement

HOLD_OFF = 0.25  # s after a claim of an address of 128..247 before other traffic (J1939-81 4.4.4.3)
MAX_HELD = 16  # requests kept for the end of the hold-off; more are dropped
DM1_CYCLE = 1.0  # s (J1939-73)
DM1_MIN_GAP = 0.1  # s: a change waits this long after the last DM1, which bounds the bus load
BOOT_SILENCE = 0.1  # s: a power cycle's restart, nothing on the bus
_EPS = 1e-9

NAMES = {PGN_REQUEST: "Request", PGN_ACK: "Acknowledgement", PGN_ADDRESS_CLAIMED: "AddressClaimed",
         PGN_COMMANDED_ADDRESS: "CommandedAddress", PGN_DM1: "DM1", PGN_DM2: "DM2", TP_CM: "TP.CM", TP_DT: "TP.DT"}
_PRIORITY = {TP_CM: 7, TP_DT: 7}  # the rest: 6
_PDU_FORMATS = frozenset((pgn >> 8) & 0xFF for pgn in NAMES)


def split_id(can_id: int) -> tuple[int, int, int, int]:
    """Priority, PGN, destination (GLOBAL for PDU2) and source address of a 29-bit identifier."""
    pgn = (can_id >> 8) & 0x3FFFF
    if (pgn >> 8) & 0xFF < 240:
        return can_id >> 26, pgn & 0x3FF00, pgn & 0xFF, can_id & 0xFF
    return can_id >> 26, pgn, GLOBAL, can_id & 0xFF


def make_id(priority: int, pgn: int, destination: int, source: int) -> int:
    pdu1 = (pgn >> 8) & 0xFF < 240
    return priority << 26 | (pgn | destination if pdu1 else pgn) << 8 | source


def is_network_frame(msg: can.Message) -> bool:
    """Whether a frame is J1939 network traffic (claims, requests, transport, DM1/DM2)."""
    return msg.is_extended_id and split_id(msg.arbitration_id)[1] in NAMES


def may_start_at_once(address: int) -> bool:
    """Addresses 0..127 and 248..253 may send right after their claim (J1939-81)."""
    return address < 128 or address > 247


@dataclass(frozen=True)
class NodeConfig:
    """What the mapping says of a node: its NAME, its preferred address, the range it may move to
    when it is arbitrary address capable, and the DTC table of what it diagnoses."""

    name: Name
    address: int
    address_range: tuple[int, int] = (128, 247)
    dtc_table: DtcTable = field(default_factory=DtcTable)
    diagnoses: bool = False  # sends DM1 (the actuator), answers DM2, DM3 and DM11 requests


class J1939Node:
    def __init__(self, config: NodeConfig, t: float = 0.0, answers: frozenset[int] = frozenset()):
        self.config = config
        self.name = config.name
        self.answers = answers  # the owner's PGNs: a request for one is answered with its frame
        self.transport = Transport()
        self.memory = Memory()
        self._faults_read: tuple = ()  # the active faults the memory last took its DTCs from
        self.counts = {"address_claims": 0, "contentions_won": 0, "contentions_lost": 0, "requests": 0,
                       "answered": 0, "nacks": 0, "commanded_address": 0, "power_cycles": 0}
        self.dm1_sent: frozenset[Dtc] = frozenset()  # the DTCs of the last DM1 sent
        self.heard: dict[int, list[tuple[Dtc, int]]] = {}  # DM1 DTCs last heard from each source
        self.heard_lamps: dict[int, int] = {}
        self.heard_at: dict[int, float] = {}  # when each source's last DM1 arrived (whole)
        self._outbox: list[can.Message] = []
        self.power_on(t, silence=0.0)

    # -- state --------------------------------------------------------------------------------

    def power_on(self, t: float, silence: float = BOOT_SILENCE) -> None:
        """Start from nothing: no address, no sessions, fault memory kept (it is non-volatile);
        the address claim goes out once ``silence`` is over."""
        self.address: int | None = None
        self.lost = False
        self._claim_at = t + silence
        self._ready_at = float("inf")
        self._online_at = float("inf")  # the end of the first claim's hold-off
        self._next_dm1 = float("inf")
        self._last_dm1 = -float("inf")
        self._dm1_pending = False
        self.others: dict[int, int] = {}  # address -> NAME value, from the claims heard
        self._cannot_claim_at: float | None = None
        self._held: list[tuple[int, int, bool]] = []  # requests heard in the hold-off: (pgn, source, specific)
        self._asked: list[int] = []  # the owner's PGNs requested and not yet handed to it
        self.transport.reset()
        self._outbox = []

    def go_online(self, t: float) -> None:
        """Be on the network at ``t`` as if booted and claimed a hold-off earlier (an offline
        run, which has no bus to wait for)."""
        self.power_on(t - HOLD_OFF, silence=0.0)
        self.frames_due(t - HOLD_OFF)

    def power_cycle(self, t: float) -> None:
        """EPC_Control's Reset: the electronics restart (``BOOT_SILENCE``), then claim again."""
        self.counts["power_cycles"] += 1
        self.power_on(t)

    def may_transmit(self, t: float) -> bool:
        """Whether the application may send: an address claimed and its hold-off over."""
        return self.address is not None and t >= self._ready_at - _EPS

    def address_of(self, name: Name, default: int | None = None) -> int | None:
        """The address another node of ``name`` claimed last, as heard (``default`` if none)."""
        return next((a for a, n in self.others.items() if n == name.value), default)

    def booting(self, t: float) -> bool:
        """Between power-on and the end of the first claim's hold-off; a node that lost its
        address is not booting, only silent."""
        return not self.lost and t < self._online_at - _EPS

    # -- receiving ----------------------------------------------------------------------------

    def receive(self, msg: can.Message, t: float) -> bool:
        """Take one frame; True if it is J1939 network traffic (consumed here, never raised)."""
        if not msg.is_extended_id or (msg.arbitration_id >> 16) & 0xFF not in _PDU_FORMATS:
            return False  # the application's frames, at the cost of one look-up
        if msg.is_error_frame or msg.is_remote_frame:
            return False
        _, pgn, destination, source = split_id(msg.arbitration_id)
        if pgn not in NAMES:
            return False
        if t < self._claim_at - _EPS:
            return True  # still booting: deaf as well as silent
        data = bytes(msg.data)
        mine = destination in (GLOBAL, self.address) and self.address is not None
        if pgn == PGN_ADDRESS_CLAIMED:
            self._claim_heard(source, data, t)
        elif pgn == PGN_REQUEST and (mine or (self.lost and destination == GLOBAL)) and len(data) >= 3:
            self._request(int.from_bytes(data[:3], "little"), source, destination, t)
        elif pgn in (TP_CM, TP_DT) and mine:
            done = self.transport.receive(pgn, source, destination, data, t)
            if done is not None:
                self._message(*done, t)
        elif pgn in (PGN_DM1, PGN_DM2, PGN_COMMANDED_ADDRESS):
            self._message(pgn, source, data, t)
        return True

    def _message(self, pgn: int, source: int, data: bytes, t: float) -> None:
        """A whole message, from one frame or reassembled."""
        if pgn == PGN_DM1:
            self.heard_lamps[source], self.heard[source] = decode_dm(data)
            self.heard_at[source] = t
        elif pgn == PGN_COMMANDED_ADDRESS and len(data) >= 9 and data[:8] == self.name.data:
            if data[8] <= 253:
                self.counts["commanded_address"] += 1
                self._claim(data[8], t)

    def _claim_heard(self, source: int, data: bytes, t: float) -> None:
        if len(data) < 8 or source == NULL:
            return
        theirs = int.from_bytes(data[:8], "little")
        if theirs == self.name.value:
            return
        for moved in [a for a, n in self.others.items() if n == theirs]:
            del self.others[moved]
        self.others[source] = theirs
        if source != self.address:
            return
        if self.name.value < theirs:
            self.counts["contentions_won"] += 1
            self._send_claim(t)  # defend the address
            return
        self.counts["contentions_lost"] += 1
        free = self._free_address()
        if self.name.arbitrary_address_capable and free is not None:
            self._claim(free, t)
        else:
            self._cannot_claim(t)

    def _free_address(self) -> int | None:
        lo, hi = self.config.address_range
        return next((a for a in range(lo, hi + 1) if a not in self.others and a != self.address), None)

    def _request(self, pgn: int, source: int, destination: int, t: float) -> None:
        self.counts["requests"] += 1
        specific = destination != GLOBAL
        if pgn == PGN_ADDRESS_CLAIMED:
            if self.lost:
                # J1939-81: Cannot Claim answers after a pseudo-random 0..153 ms, here one
                # derived from the NAME so that two lost nodes do not collide and runs repeat.
                self._cannot_claim_at = t + (self.name.value % 154) * 1e-3
            else:
                self._send_claim(t)
            return
        if self.lost:
            return
        if not self.may_transmit(t):
            # In the claim's hold-off nothing else may go out (J1939-81), but the request was
            # heard: it is answered when the hold-off ends, well within the 1.25 s a requester
            # waits (J1939-21), rather than lost. The same request twice is answered once.
            if (pgn, source, specific) not in self._held and len(self._held) < MAX_HELD:
                self._held.append((pgn, source, specific))
            return
        self._answer(pgn, source, specific, t)

    def _answer(self, pgn: int, source: int, specific: bool, t: float) -> None:
        diagnostic = self.config.diagnoses and pgn in (PGN_DM1, PGN_DM2, PGN_DM3, PGN_DM11)
        if diagnostic and pgn in (PGN_DM1, PGN_DM2):
            payload = self.memory.dm1() if pgn == PGN_DM1 else self.memory.dm2()
            self._send_message(pgn, payload, source if specific else GLOBAL, t)
        elif diagnostic:
            if pgn == PGN_DM3:
                self.memory.clear_previous()
            else:
                self.memory.clear_all()
                self._dm1_pending = bool(self.memory.active)  # their counts start again
            if specific:
                self._acknowledge(ACK, pgn, source)
        elif pgn in self.answers:
            # J1939-21: a node answers a request, global or to it, for a PGN it sends; the owner
            # sends the message's frame as it stands, the same request twice in a period once.
            self.counts["answered"] += 1
            if pgn not in self._asked:
                self._asked.append(pgn)
        elif specific:  # J1939-21: a request to a global address is never NACKed
            self.counts["nacks"] += 1
            self._acknowledge(NACK, pgn, source)

    # -- sending ------------------------------------------------------------------------------

    def pop_asked(self) -> list[int]:
        """The owner's PGNs (``answers``) requested since the last call, for it to send now."""
        asked, self._asked = self._asked, []
        return asked

    def frames_due(self, t: float, faults=()) -> list[can.Message]:
        """What the node sends at ``t``; ``faults`` are the active (kind, parameters) pairs the
        DTC table turns into DM1 (read again only when they differ from the last ones read)."""
        if t >= self._claim_at - _EPS and self.address is None and not self.lost:
            self._claim(self.config.address, t)
        if self._cannot_claim_at is not None and t >= self._cannot_claim_at - _EPS:
            self._cannot_claim_at = None
            self._put(PGN_ADDRESS_CLAIMED, GLOBAL, self.name.data, NULL)
        if self._held and self.may_transmit(t):
            held, self._held = self._held, []
            for pgn, source, specific in held:
                self._answer(pgn, source, specific, t)
        if self.config.diagnoses and self.may_transmit(t):
            # The rules read the faults' kinds and parameters only, so the table is read again
            # only when the active faults change: a period with the same faults costs a compare.
            faults = tuple(faults)
            if faults != self._faults_read:
                self._faults_read = faults
                if self.memory.update(self.config.dtc_table.raised(faults)):
                    self._dm1_pending = True
            if t >= self._ready_at - _EPS and self._next_dm1 == float("inf"):
                self._next_dm1 = t
            change = self._dm1_pending and t >= self._last_dm1 + DM1_MIN_GAP - _EPS
            if change or t >= self._next_dm1 - _EPS:
                if self._send_message(PGN_DM1, self.memory.dm1(), GLOBAL, t):
                    self.dm1_sent = frozenset(self.memory.active)
                    self._dm1_pending = False
                    self._last_dm1, self._next_dm1 = t, t + DM1_CYCLE
        if self.address is not None and self.transport.active:
            for pgn, destination, data in self.transport.poll(t):
                self._put(pgn, destination, data)
        if not self._outbox:
            return []
        out, self._outbox = self._outbox, []
        return out

    def message_of(self, msg: can.Message) -> str:
        """The name of a J1939 frame ("" for others)."""
        if not msg.is_extended_id:
            return ""
        _, pgn, _, source = split_id(msg.arbitration_id)
        if pgn == PGN_ADDRESS_CLAIMED and source == NULL:
            return "CannotClaim"
        return NAMES.get(pgn, "")

    def _claim(self, address: int, t: float) -> None:
        if address != self.address:
            self._held = [r for r in self._held if not r[2]]  # those asked of the address left
        self.address = address
        self._ready_at = t if may_start_at_once(address) else t + HOLD_OFF
        self._online_at = min(self._online_at, self._ready_at)
        self._send_claim(t)

    def _send_claim(self, t: float) -> None:
        self.counts["address_claims"] += 1
        self._put(PGN_ADDRESS_CLAIMED, GLOBAL, self.name.data)

    def _cannot_claim(self, t: float) -> None:
        """Lost the address with nowhere to go: say so from the null address, then stay silent."""
        self.address, self.lost = None, True
        self._ready_at = float("inf")
        self._held = []  # asked of an address no longer this node's
        self.transport.reset()
        self._put(PGN_ADDRESS_CLAIMED, GLOBAL, self.name.data, NULL)

    def _send_message(self, pgn: int, payload: bytes, destination: int, t: float) -> bool:
        """Up to 8 bytes in one frame, more by the transport: BAM to everyone, CMDT to one."""
        if len(payload) <= 8:
            self._put(pgn, destination, payload)
            return True
        if destination == GLOBAL and self.transport.busy:
            return False  # one BAM at a time: DM1 goes once the current one is through
        return self.transport.send(pgn, payload, destination, t)

    def _acknowledge(self, control: int, pgn: int, requester: int) -> None:
        # J1939-21 (2006 on): to the global address, the requester's address in byte 5.
        self._put(PGN_ACK, GLOBAL, bytes([control, 0xFF, 0xFF, 0xFF, requester]) + pgn.to_bytes(3, "little"))

    def _put(self, pgn: int, destination: int, data: bytes, source: int | None = None) -> None:
        source = self.address if source is None else source
        self._outbox.append(can.Message(arbitration_id=make_id(_PRIORITY.get(pgn, 6), pgn, destination, source),
                                        is_extended_id=True, data=data, check=False))


def node_for(codec, t: float = 0.0, answers: bool = False) -> J1939Node | None:
    """The J1939 node of a codec's side when the mapping gives that DBC node a NAME, else None.

    With ``answers`` the owner answers requests for the broadcast (PDU2) PGNs its codec sends:
    the node hands them over (``pop_asked``) instead of NACKing them."""
    config = codec.matrix.j1939.get(codec.sender)
    if config is None:
        return None
    own = frozenset(codec.by_pgn) if answers else frozenset()
    return J1939Node(config, t, own)
