"""The fail-safe under receive floods: how long after the ECU's last command the valves go off.

Three floods: junk frames injected every period on the virtual clock (``virtual_flood``), a
receive queue filling at a given rate on the real-time clock (``rate_flood``), and cangen on a
SocketCAN channel against ``epc-hil run`` in its own process (``cangen_flood``). Each figure
is the time from the last valid command's arrival to the first period whose duties are zero;
the command timeout plus one period is the most it may be. ``epc-hil bench --flood`` prints them.
"""

import math
import os
import subprocess
import sys
import time

import can
import numpy as np

from epc_hil.codec import EcuCodec, PlantCodec
from epc_hil.plant.cases import initial_state
from epc_hil.plant.params import load_params
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.clock import RealTimeClock, VirtualClock
from epc_hil.runtime.loop import PeriodLoop
from epc_hil.solver import make_stepper

# PGN 0xFEF1 (cruise control / vehicle speed) from address 0x00: traffic of another ECU that
# the matrix does not know, as a busy vehicle bus carries.
JUNK_ID = 0x18FEF100
STALE_READS = 5
DUTIES = np.array([0.5, 0.0, 0.0, 0.0])  # small load valve half open: the plant moves slowly


def _emulator(channel: str, clock) -> PeriodLoop:
    link = BusLink(lambda: can.Bus(interface="virtual", channel=channel), lambda t, text: None)
    stepper = make_stepper("realtime", load_params(), initial_state("engaged"))
    return PeriodLoop(link, PlantCodec(seed=0), stepper, clock)


def _junk(n: int = 0) -> can.Message:
    return can.Message(arbitration_id=JUNK_ID, is_extended_id=True, data=n.to_bytes(8, "little"))


def virtual_flood(junk_per_period: int = 1000, alive: float = 0.5, give_up: float = 2.0,
                  period: float = 1e-3) -> dict:
    """On the virtual clock: ``junk_per_period`` unknown frames before every period, commands
    every 5 ms for ``alive`` s, then junk only. Times are simulated. The run goes on after the
    valves switch off until every command sent has been read, or ``STALE_READS`` more, stale
    by then, have come out of the backlog (they must not switch the valves on again), or
    ``give_up`` s of silence."""
    channel = f"flood-virtual-{os.getpid()}"
    emulator = _emulator(channel, VirtualClock(period))
    ecu_bus = can.Bus(interface="virtual", channel=channel)
    ecu = EcuCodec(emulator.codec.matrix)
    junk = _junk()
    t_last = t_off = None
    read_at_off = sent = 0
    try:
        for k in range(round((alive + give_up) / period)):
            t = k * period
            if t < alive and k % 5 == 0:
                for frame in ecu.command_frames(DUTIES, t):
                    ecu_bus.send(frame)
                    sent += 1
                t_last = t  # sent during the period that ends at t: drained at t
            for _ in range(junk_per_period):
                ecu_bus.send(junk)
            emulator.step()
            while ecu_bus.recv(timeout=0) is not None:
                pass
            read = emulator.codec.counts["ok"]
            if t < alive:
                on_when_silenced = not emulator.timed_out
            if t >= alive and emulator.timed_out and t_off is None:
                t_off, read_at_off = t, read
            elif not emulator.timed_out:
                t_off = None  # on again: not off for good
            if t_off is not None and (read == sent or read - read_at_off >= STALE_READS):
                break
    finally:
        emulator.close()
        ecu_bus.shutdown()
    return _figure("virtual clock, virtual bus", emulator, t_last, t_off, period,
                   junk_per_period=junk_per_period, on_when_silenced=on_when_silenced, stale_reads=emulator.codec.counts["ok"] - read_at_off)


class FloodedBus(can.BusABC):
    """A receive queue that a flood of ``rate`` unknown frames per second and an ECU's commands
    (every 5 ms for ``alive`` s after the first receive) fill on the wall clock, each frame
    stamped with its arrival. It stands for an interface that receives them: no sending thread
    competes for the interpreter, so the loop meets the flood alone. Sent frames vanish."""

    def __init__(self, rate: float, alive: float, ecu: EcuCodec):
        super().__init__(channel="flood")
        self.rate, self.alive, self.ecu = rate, alive, ecu
        self.t0 = None
        self.junk = self.commands = 0
        self.last_command = None  # wall time of the last command's arrival

    def send(self, msg, timeout=None):
        pass

    def _recv_internal(self, timeout):
        now = time.time()
        if self.t0 is None:
            self.t0 = now
        t_junk = self.t0 + self.junk / self.rate
        t_command = self.t0 + 0.005 * self.commands
        if t_command - self.t0 < self.alive and t_command <= min(t_junk, now):
            (msg,) = self.ecu.command_frames(DUTIES, t_command - self.t0)
            msg.timestamp, self.last_command = t_command, t_command
            self.commands += 1
            return msg, False
        if t_junk <= now:
            msg = _junk(self.junk)
            msg.timestamp = t_junk
            self.junk += 1
            return msg, False
        return None, False


def rate_flood(rate: float = 35_000.0, alive: float = 1.0, give_up: float = 10.0, period: float = 1e-3) -> dict:
    """On the real-time clock: ``rate`` unknown frames per second arrive (``FloodedBus``)
    among commands every 5 ms for ``alive`` s, then the commands stop."""
    ecu = EcuCodec()
    bus = FloodedBus(rate, alive, ecu)
    link = BusLink(lambda: bus, lambda t, text: None)
    stepper = make_stepper("realtime", load_params(), initial_state("engaged"))
    emulator = PeriodLoop(link, PlantCodec(ecu.matrix, seed=0), stepper, RealTimeClock(period))
    t_off = None
    waited = []  # age of the newest command read, while the ECU was alive
    emulator._warm_up()  # loading compiled code is no part of the flood
    emulator.clock.start()
    bus.t0 = started = time.time()
    last_arrival = started + 0.005 * (math.ceil(alive / 0.005) - 1)
    try:
        # Until the valves are off for good: the last command read, or none left to read.
        while time.time() - started < alive + give_up:
            emulator.step()
            if time.time() - started < alive and bus.last_command is not None:
                waited.append(time.time() - bus.last_command)
            elif emulator.timed_out and t_off is None:
                t_off = time.time()
            elif not emulator.timed_out:
                t_off = None
            if t_off is not None and bus.last_command == last_arrival:
                break
    finally:
        emulator.close()
    return _figure("real-time clock, flooded receive queue", emulator, last_arrival, t_off, period,
                   rate=rate, overruns=emulator.clock.overruns, cycles=emulator.cycles,
                   command_age_p50=float(np.median(waited)) if waited else math.nan)


def cangen_flood(channel: str = "vcan0", cangen: tuple[str, ...] = ("-g", "0", "-i", "-e", "-I", "18FEF100", "-L", "8"),
                 alive: float = 2.0, give_up: float = 10.0, period: str = "4ms") -> dict:
    """``epc-hil run`` on a SocketCAN ``channel`` in its own process, cangen flooding it, and
    this process as the ECU: commands every 5 ms for ``alive`` s, then silence. The figure is
    from the last command sent to the first EPC_Voltages frame (every 10 ms) showing 0 V."""
    run = subprocess.Popen([sys.executable, "-m", "epc_hil", "run", "-i", "socketcan", "-c", channel,
                            "--period", period, "--status-every", "1000"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ecu = EcuCodec()
    listen = [{"can_id": box.message.frame_id & 0x3FFFF00, "can_mask": 0x3FFFF00, "extended": True}
              for box in ecu.receiver.inboxes.values()]
    bus = can.Bus(interface="socketcan", channel=channel, can_filters=listen)
    flood = None
    try:
        _await(lambda: "run_state" in ecu.status, bus, ecu, 60.0, "no status frame from the emulator")
        flood = subprocess.Popen(["cangen", channel, *cangen], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        t0, next_send = time.time(), 0.0
        while (now := time.time()) - t0 < alive:
            if now - t0 >= next_send:
                for frame in ecu.command_frames(DUTIES, now - t0):
                    bus.send(frame)
                t_last = time.time()
                next_send += 0.005
            _take(bus, ecu, 0.001)
        on = ecu.value("u_term_sl")
        t_off = None
        end = time.time() + give_up
        while time.time() < end and t_off is None:
            msg = bus.recv(timeout=0.01)
            if msg is not None and ecu.receive(msg, msg.timestamp) and ecu.value("u_term_sl") < 1.0:
                t_off = msg.timestamp
    finally:
        if flood is not None:
            flood.kill()
            flood.wait()
        run.terminate()
        summary = run.communicate(timeout=60)[0]
        bus.shutdown()
    figure = {"flood": f"cangen {' '.join(cangen)} on {channel}, epc-hil run --period {period}",
              "u_term_sl_while_commanded": on,
              "off_after_s": None if t_off is None else t_off - t_last}
    figure["summary"] = summary.strip()
    return figure


def _take(bus, ecu, timeout):
    msg = bus.recv(timeout=timeout)
    if msg is not None:
        ecu.receive(msg, msg.timestamp)


def _await(done, bus, ecu, timeout, why):
    end = time.time() + timeout
    while not done():
        if time.time() > end:
            raise RuntimeError(why)
        _take(bus, ecu, 0.05)


def _figure(flood: str, emulator: PeriodLoop, t_last, t_off, period: float, **extra) -> dict:
    return {"flood": flood, **extra, "period": period, "command_timeout": emulator.codec.command_timeout,
            "off_after_s": None if t_off is None or t_last is None else t_off - t_last,
            "frames_in": dict(emulator.codec.counts), "bus": dict(emulator.link.counts)}


def format_flood(results: dict) -> str:
    lines = ["fail-safe under receive floods: from the last command's arrival to the valves off"]
    for r in results.values():
        off = r["off_after_s"]
        rate = f", {r['rate']} frames/s" if "rate" in r else ""
        junk = f", {r['junk_per_period']} frames per period" if "junk_per_period" in r else ""
        on = (f" (the newest command read was {r['command_age_p50'] * 1e3:.0f} ms old, median, "
              f"while the ECU sent)") if "command_age_p50" in r else ""
        lines.append(f"  {r['flood']}{rate}{junk}: "
                     + ("never, within the run" if off is None else f"{off * 1e3:.1f} ms") + on)
    return "\n".join(lines)


if __name__ == "__main__":  # one flood alone, also against another checkout on PYTHONPATH
    kind = sys.argv[1] if len(sys.argv) > 1 else "virtual"
    print({"virtual": virtual_flood, "rate": rate_flood, "cangen": cangen_flood}[kind]())
