"""What a live view sees of the emulator after a period: one nested dict of plain numbers.

The stream sends it as it is (PlotJuggler flattens the nesting into ``plant/p_ch`` and the
like); the web page keeps a window of them. It is built in the loop's thread, after the timed
part of the period, from values the loop has already computed: no percentile, no copy of the
state beyond a few dozen floats.
"""

from epc_hil.plant.state import INPUT_NAMES, SIGNAL_NAMES, STATE_NAMES
from epc_hil.scenarios.faults import GROUPS

# The status frame's RunState value table (dbc/epc.dbc); a number, so that PlotJuggler plots it.
RUN_STATE_CODES = {"Stopped": 0, "Running": 1, "Paused": 2, "Fault": 3}


def snapshot(emulator) -> dict:
    """The newest period of ``emulator`` (``epc_hil.runtime.loop.Emulator``)."""
    status = emulator.status()
    lateness, execution = emulator.last_timing
    codec, link = emulator.codec, emulator.link
    signals = emulator.signals.tolist() if emulator.signals is not None else [float("nan")] * len(SIGNAL_NAMES)
    return {
        # The frame log's time base: wall time on the real-time clock, simulated on the virtual one.
        "timestamp": emulator.clock.epoch + emulator.clock.now(),
        "t": status["sim_time"],
        "run_state": RUN_STATE_CODES[status["run_state"]],
        "signal": dict(zip(SIGNAL_NAMES, signals)),  # as the sensors report them
        "state": dict(zip(STATE_NAMES, emulator.stepper.x.tolist())),
        "duty": dict(zip(INPUT_NAMES, emulator.u.tolist())),
        "command_timed_out": int(emulator.timed_out),
        "faults": {g: (status["active_faults"] >> i) & 1 for i, g in enumerate(GROUPS)},
        "loop": {"cycles": emulator.cycles, "lateness": lateness, "execution": execution,
                 "overruns": status["overruns"], "rt_factor": status["rt_factor"]},
        "bus": {"up": int(link.up), "frames_in": sum(codec.counts.values()),
                "frames_out": sum(emulator.frames_out.values()),
                "protection_errors": codec.protection_errors, "command_timeouts": codec.timeouts,
                **link.counts},
    }
