"""Cost of the codec's share of one period: take a command frame, send the frames due.

All figures are microseconds per call on the plant side, as the runtime loop drives it at
its default 1 ms period. Calls are timed one by one and the median taken, so that a busy
shared machine shows the code's cost rather than the scheduler's; the p99 shows the rest.
``python_reference_us`` (a fixed pure-Python loop) says how fast the machine ran meanwhile.
"""

import time

import numpy as np

from epc_hil.codec.database import Matrix, load
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.plant.state import D_NOMINAL, SIGNAL_NAMES

PERIOD = 1e-3  # s, the runtime's default
HYPERPERIOD = 0.1  # s, the least common multiple of the default cycle times
TARGET_US = 100.0  # one period's CAN work


def _median_call_us(call, n: int) -> float:
    """Median over ``n`` individually timed calls ``call(k)``, in microseconds."""
    samples = np.empty(n)
    for k in range(n):
        start = time.perf_counter_ns()
        call(k)
        samples[k] = time.perf_counter_ns() - start
    return float(np.median(samples)) / 1e3


def _python_reference(k: int) -> None:
    sum(range(1000))


def _signals() -> np.ndarray:
    """A plausible sensed signal vector: mid-stroke, pressurised, one valve on."""
    values = dict(i_sl=1.6, p_ch=4.2e5, x_pst=0.0125, u_term_sl=23.5, T_ch=301.0,
                  U_sup=D_NOMINAL[0], p_sup=D_NOMINAL[1], T_sup=D_NOMINAL[2], p_amb=D_NOMINAL[3], T_amb=D_NOMINAL[4])
    return np.array([values.get(name, 0.0) for name in SIGNAL_NAMES])


def measure(matrix: Matrix | None = None, calls: int = 10_000) -> dict:
    """Microseconds per call of each piece of one period's CAN work, and the busiest period's sum."""
    matrix = matrix or load()
    plant, ecu = PlantCodec(matrix, seed=0), EcuCodec(matrix)
    signals = _signals()
    status = {"run_state": "Running", "rt_factor": 1.0, "overruns": 0, "active_faults": 0}
    commands = [ecu.command_frames(np.array([0.35, 0.0, 0.0, 0.0]), k * PERIOD)[0] for k in range(calls)]

    # Time each 1 ms period of successive hyperperiods; where in the hyperperiod a period
    # falls decides which frames it sends.
    n_positions = round(HYPERPERIOD / PERIOD)
    hyperperiods = max(calls // n_positions, 5)
    cost = np.empty((hyperperiods, n_positions))
    frames_at = np.zeros(n_positions, dtype=int)
    for h in range(hyperperiods):
        for k in range(n_positions):
            t = (h * n_positions + k) * PERIOD
            start = time.perf_counter_ns()
            frames = plant.frames_due(t, signals, status)
            cost[h, k] = (time.perf_counter_ns() - start) / 1e3
            frames_at[k] = len(frames)
    per_position = np.median(cost, axis=0)
    busiest = int(np.argmax(per_position))
    everything = PlantCodec(matrix)  # a long period (10 ms or more) or a late call sends every message

    figures = {
        "receive_command_us": _median_call_us(lambda k: plant.receive(commands[k], k * PERIOD), calls),
        "command_us": _median_call_us(lambda k: plant.command(k * PERIOD), calls),
        "frames_due_mean_us": float(np.mean(per_position)),
        "frames_due_busiest_us": float(per_position[busiest]),
        "frames_in_busiest_period": int(frames_at[busiest]),
        "frames_due_p99_us": float(np.percentile(cost, 99)),
        "frames_due_all_at_once_us": _median_call_us(
            lambda k: everything.frames_due(1.0 + k, signals, status), max(calls // 10, 100)),
        "frames_all_at_once": len(everything.frames_due(0.5, signals, status)),
        "commands_accepted": plant.counts["ok"] / len(commands),
        "python_reference_us": _median_call_us(_python_reference, max(calls // 10, 100)),
        "target_us": TARGET_US,
    }
    figures["cycle_us"] = figures["receive_command_us"] + figures["command_us"] + figures["frames_due_busiest_us"]
    return figures


def report(figures: dict) -> str:
    """The figures of ``measure`` as lines for a terminal."""
    f = figures
    verdict = "within" if f["cycle_us"] < f["target_us"] else "OVER"
    return "\n".join([
        "codec, plant side, per 1 ms period (medians, us):",
        f"  receive one command frame   {f['receive_command_us']:8.1f}",
        f"  command(t)                  {f['command_us']:8.1f}",
        f"  frames_due, mean period     {f['frames_due_mean_us']:8.1f}",
        f"  frames_due, busiest period  {f['frames_due_busiest_us']:8.1f}  ({f['frames_in_busiest_period']} frame(s))",
        f"  frames_due, p99 of periods  {f['frames_due_p99_us']:8.1f}  (includes the machine's preemptions)",
        f"  one period's CAN work       {f['cycle_us']:8.1f}  {verdict} the {f['target_us']:.0f} us target",
        f"  all {f['frames_all_at_once']} frames at once        {f['frames_due_all_at_once_us']:8.1f}  (a period of 10 ms or more)",
        f"  machine: pure-Python reference loop {f['python_reference_us']:.1f} us",
    ])
