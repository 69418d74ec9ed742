"""Cost of the codec's share of one period: take a command frame, send the frames due.

All figures are microseconds per call on the plant side, as the runtime loop drives it at
its default 1 ms period. Each is a median over repeats, so that a busy shared machine shows
its typical cost rather than its worst scheduling hiccup. ``python_reference_us`` (a fixed
pure-Python loop) says how fast the machine ran meanwhile.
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


def _median_us(run, calls: int, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter_ns()
        run()
        samples.append((time.perf_counter_ns() - start) / calls / 1e3)
    return float(np.median(samples))


def _python_reference() -> None:
    sum(range(1000))


def _signals() -> np.ndarray:
    """A plausible sensed signal vector: mid-stroke, pressurised, one valve on."""
    values = dict(i_sl=1.6, p_ch=4.2e5, x_pst=0.0125, u_term_sl=23.5, T_ch=301.0,
                  U_sup=D_NOMINAL[0], p_sup=D_NOMINAL[1], T_sup=D_NOMINAL[2], p_amb=D_NOMINAL[3], T_amb=D_NOMINAL[4])
    return np.array([values.get(name, 0.0) for name in SIGNAL_NAMES])


def measure(matrix: Matrix | None = None, calls: int = 2000, repeats: int = 5) -> dict:
    """Microseconds per call of each piece of one period's CAN work, and the busiest period's sum."""
    matrix = matrix or load()
    plant, ecu = PlantCodec(matrix, seed=0), EcuCodec(matrix)
    signals = _signals()
    status = {"run_state": "Running", "rt_factor": 1.0, "overruns": 0, "active_faults": 0}
    commands = [ecu.command_frames(np.array([0.35, 0.0, 0.0, 0.0]), k * PERIOD)[0] for k in range(calls * repeats)]
    feed = iter(commands)

    def receive():
        for k in range(calls):
            plant.receive(next(feed), k * PERIOD)

    def command():
        for _ in range(calls):
            plant.command(0.0)

    # Time each 1 ms period of successive hyperperiods; where in the hyperperiod a period
    # falls decides which frames it sends.
    n_positions = round(HYPERPERIOD / PERIOD)
    hyperperiods = max(calls // n_positions, 5) * repeats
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
    everything = PlantCodec(matrix)
    jump = [0.0]

    def all_at_once():  # a long period (10 ms or more) or a late call sends every message
        for _ in range(calls):
            jump[0] += 1.0
            everything.frames_due(jump[0], signals, status)

    figures = {
        "receive_command_us": _median_us(receive, calls, repeats),
        "command_us": _median_us(command, calls, repeats),
        "frames_due_mean_us": float(np.mean(per_position)),
        "frames_due_busiest_us": float(per_position[busiest]),
        "frames_in_busiest_period": int(frames_at[busiest]),
        "frames_due_all_at_once_us": _median_us(all_at_once, calls, repeats),
        "frames_all_at_once": len(everything.frames_due(jump[0] + 1.0, signals, status)),
        "commands_accepted": plant.counts["ok"] / len(commands),
        "python_reference_us": _median_us(_python_reference, 1, calls),
        "target_us": TARGET_US,
    }
    figures["cycle_us"] = figures["receive_command_us"] + figures["command_us"] + figures["frames_due_busiest_us"]
    return figures
