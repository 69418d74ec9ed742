"""``epc-hil demo``: the emulator and the reference ECU on an in-process bus, in real time.

Two runs, each with a fresh emulator (its own thread, 1 ms period, the real-time clock) and
the reference ECU (the calling thread, its command cycle time) on a private python-can
``virtual`` bus: three gear shifts, then one fault scenario with its verdicts. What the ECU
sees and does is printed as it happens and plotted at the end.
"""

import sys
import threading
from pathlib import Path

from epc_hil.cli._live import LiveViews, add_live_arguments
from epc_hil.cli._options import add_period, seconds, shift_count
from epc_hil.codec.database import load
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.ecu.controller import ClutchEcu, EcuParams
from epc_hil.ecu.node import EcuNode
from epc_hil.ecu.program import shifts
from epc_hil.ecu.recording import EcuRecording
from epc_hil.emulator import Emulator
from epc_hil.errors import ConfigError
from epc_hil.runtime.summary import format_summary
from epc_hil.runtime.virtual import LockstepBus
from epc_hil.scenarios.format import load_scenario
from epc_hil.scenarios.report import summary_lines
from epc_hil.scenarios.runner import EXAMPLES

DEFAULT_SCENARIO = EXAMPLES / "pressure-sensor-fails.toml"
SHIFT_GAP = 0.3  # s between the end of one gear shift and the start of the next
MAX_SHIFT_TIME = 5.0  # s a shift may take before the demo gives up on it
GIL_SWITCH = 2e-4  # s: the interpreter's switch interval while the two loops share it


def add_subparser(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="run the emulator and the reference ECU on an in-process bus: shifts, a fault, a plot",
        description="The emulator and the reference clutch ECU on an in-process python-can "
        "virtual bus, in real time: gear shifts, then a fault scenario with its verdicts; "
        "prints what happens as it happens, a summary, and writes a plot. No hardware, no root.",
    )
    parser.add_argument("--shifts", type=shift_count, default=3, metavar="N", help="gear shifts (default: 3)")
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, metavar="FILE.toml",
                        help="fault scenario with an [ecu] program (default: %(default)s)")
    add_period(parser, "emulator period")
    parser.add_argument("--plot", type=Path, default=Path("out/demo.png"), metavar="FILE.png",
                        help="where the plot goes (default: %(default)s)")
    parser.add_argument("--every", type=seconds, default=0.25, metavar="T",
                        help="time between live lines (default: 0.25s)")
    add_live_arguments(parser)
    parser.set_defaults(func=_demo)


class _Live:
    """Prints the ECU's events as they come and a status line every ``every`` s."""

    def __init__(self, every: float, label: str, offset: float, stream=sys.stdout):
        self.every, self.label, self.offset, self.stream = every, label, offset, stream
        self._next, self._printed = 0.0, 0

    def __call__(self, node: EcuNode, t: float) -> None:
        ecu = node.ecu
        for notice in ecu.notices[self._printed:]:
            self._line(notice.t, f"ECU  {notice.text}")
        self._printed = len(ecu.notices)
        if t >= self._next and "x_pst" in ecu.seen:
            self._next += self.every
            md = "  ".join(f"{100 * m:3.0f}" for m in node.duties)
            self._line(t, f"{ecu.phase:<12} x_pst {ecu.seen['x_pst'] * 1e3:6.2f} mm  "
                          f"p_ch {ecu.seen['p_ch'] / 1e5:5.2f} bar  md sl bl se be % {md}")

    def _line(self, t: float, text: str) -> None:
        print(f"[{self.label} {t + self.offset:6.2f} s] {text}", file=self.stream, flush=True)


def _run_pair(emulator: Emulator, node: EcuNode, live: _Live, duration: float,
              until_finished: bool, views: LiveViews) -> float:
    """The emulator in its thread and the ECU here, until the ECU is done; the time run.

    The ECU reads the emulator's simulated time: it waits while the emulator loads its compiled
    plant, and on a machine too loaded to keep real time, plant and controller slow down alike
    (the overruns say so) and a scenario's events and the ECU's program keep the file's order."""
    with views.attached(emulator):
        emulator.start()
        try:
            t = node.run(duration, until_finished=until_finished, on_tick=live,
                         stop=lambda: not emulator.running, clock=lambda: emulator.t)
        finally:
            node.bus.shutdown()
            emulator.stop("demo run over")  # raises what stopped the plant, if anything did
    return t


def _pair(matrix, period: float, ecu: ClutchEcu, recording: EcuRecording, scenario=None, on_event=None):
    emulator = Emulator(matrix=matrix, period=period, scenario=scenario, on_event=on_event,
                        report=lambda t, text: print(f"bus  {t:.3f} s  {text}"))
    # The ECU's end of the channel as the lock-step runs have it: python-can's own virtual bus
    # deep-copies each frame and polls to receive, Python work that the emulator's wake-ups
    # then wait behind.
    node = EcuNode(LockstepBus(channel=emulator.channel), ecu, EcuCodec(matrix), recording)
    return emulator, node


def _demo(args) -> int:
    # Two real-time loops share one interpreter: hand the GIL over well within a period, not
    # after Python's default 5 ms, or each loop would make the other late by that much.
    sys.setswitchinterval(GIL_SWITCH)
    matrix = load()
    scenario = load_scenario(args.scenario)
    if scenario.ecu is None:
        raise ConfigError(f"{args.scenario}: no [ecu] table: the demo needs a closed-loop scenario")
    recording = EcuRecording()
    ecus = []  # the ECU of the run going on: its set-point goes to the page
    with LiveViews(args, extra=lambda: {"setpoint": ecus[-1].x_set if ecus else None}) as views:
        if views.lines:
            print("\n".join(views.lines), flush=True)
        print(f"== {args.shifts} gear shifts: emulator ({args.period * 1e3:g} ms period, real-time clock) "
              "and reference ECU on an in-process virtual bus", flush=True)
        shifting = ClutchEcu(shifts(args.shifts, first=0.2))
        ecus.append(shifting)
        emulator, node = _pair(matrix, args.period, shifting, recording)
        with emulator:
            t_shifts = _run_pair(emulator, node, _Live(args.every, "shifts", 0.0), MAX_SHIFT_TIME * args.shifts,
                                 until_finished=True, views=views)
        shift_summary = emulator.summary()

        print(f"== fault scenario {scenario.name}: {scenario.description}", flush=True)
        steps, shift = scenario.ecu
        faulted = ClutchEcu(steps, EcuParams(shift=shift))
        ecus.append(faulted)
        recording.new_run(t_shifts + SHIFT_GAP, scenario.name)
        emulator, node = _pair(matrix, args.period, faulted, recording, scenario,
                               on_event=lambda r: print(f"[fault  {r.t + recording.t_offset:6.2f} s] EMULATOR {r}",
                                                        flush=True))
        with emulator:
            _run_pair(emulator, node, _Live(args.every, "fault ", recording.t_offset), scenario.duration,
                      until_finished=False, views=views)
            outcome = emulator.outcome()
            views.publish()  # the verdicts the end decided, for the page that stays

        print("== summary")
        for k, s in enumerate(shifting.shifts, 1):
            print(f"gear shift {k}: {s}")
        print(f"ECU under {scenario.name}: {faulted.fault or 'no fault latched'}")
        for line in summary_lines(outcome):
            print(line)
        print("emulator during the shifts:\n  " + format_summary(shift_summary).replace("\n", "\n  "))
        if (dropped := views.summary()) is not None:
            print(dropped)
        title = f"epc-hil demo: {args.shifts} gear shifts, then {scenario.name}"
        try:
            print(f"plot: {recording.plot(args.plot, title)}")
        except ConfigError as exc:  # matplotlib is an optional extra: the demo ran all the same
            print(f"no plot: {exc}")
        all_done = len(shifting.shifts) == args.shifts and all(s.done for s in shifting.shifts)
        if views.dashboard is not None:
            _serve_until_interrupted(views.dashboard)
    return 0 if all_done and outcome.passed else 1


def _serve_until_interrupted(dashboard) -> None:
    """Keep the page up after the demo, for a look at the end of the run, until Ctrl-C."""
    print(f"the page stays at {dashboard.url} until Ctrl-C", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
