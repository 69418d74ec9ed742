"""Cost of the codec's share of one period: take a command frame, send the frames due.

Figures are medians over repeats, in microseconds per call, on the plant side as the
runtime loop drives it. "Worst cycle" is a period in which every sensor and status frame
falls due together (every 100 ms with the default cycle times).
"""

import time

import numpy as np

from epc_hil.codec.database import Matrix, load
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.plant.state import D_NOMINAL, SIGNAL_NAMES

PERIOD = 1e-3  # s, the runtime's default
EVERY_FRAME_DUE = 0.1  # s, a common multiple of the default cycle times


def _per_call_us(run, calls: int, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter_ns()
        run()
        samples.append((time.perf_counter_ns() - start) / calls / 1e3)
    return float(np.median(samples))


def _signals() -> np.ndarray:
    """A plausible sensed signal vector: mid-stroke, pressurised, one valve on."""
    values = dict(i_sl=1.6, p_ch=4.2e5, x_pst=0.0125, u_term_sl=23.5, T_ch=301.0,
                  U_sup=D_NOMINAL[0], p_sup=D_NOMINAL[1], T_sup=D_NOMINAL[2], p_amb=D_NOMINAL[3], T_amb=D_NOMINAL[4])
    return np.array([values.get(name, 0.0) for name in SIGNAL_NAMES])


def measure(matrix: Matrix | None = None, calls: int = 2000, repeats: int = 5) -> dict:
    """Microseconds per call of each piece of the codec's work in one period, and their sum."""
    matrix = matrix or load()
    plant, ecu = PlantCodec(matrix, seed=0), EcuCodec(matrix)
    signals = _signals()
    status = {"run_state": "Running", "rt_factor": 1.0, "overruns": 0, "active_faults": 0}
    duties = np.array([0.35, 0.0, 0.0, 0.0])
    commands = [ecu.command_frames(duties, k * PERIOD)[0] for k in range(calls * repeats)]
    feed = iter(commands)

    def receive():
        for k in range(calls):
            plant.receive(next(feed), k * PERIOD)

    def command():
        for k in range(calls):
            plant.command(0.0)

    clock = [0.0]  # simulated time, only ever forward: a frame is due once per slot

    def cycles(step: float):
        def run():
            for _ in range(calls):
                clock[0] += step
                plant.frames_due(clock[0], signals, status)
        return run

    figures = {
        "receive_command_us": _per_call_us(receive, calls, repeats),
        "command_us": _per_call_us(command, calls, repeats),
        "frames_due_worst_us": _per_call_us(cycles(EVERY_FRAME_DUE), calls, repeats),
        "frames_due_mean_us": _per_call_us(cycles(PERIOD), calls, repeats),
        "frames_in_worst_cycle": len(plant.frames_due(clock[0] + EVERY_FRAME_DUE, signals, status)),
    }
    figures["commands_accepted"] = plant.counts["ok"] / len(commands)
    figures["cycle_worst_us"] = (figures["receive_command_us"] + figures["command_us"]
                                 + figures["frames_due_worst_us"])
    return figures
