"""Names, order and units of the plant's states, inputs, disturbances and signals.

The order is the paper's (Szimandl & Németh 2013, eqs. 51-54); every module indexes the
state, input, disturbance and signal vectors through these constants.
"""

import numpy as np

VALVES = ("sl", "bl", "se", "be")  # small load, big load, small exhaust, big exhaust

STATE_NAMES = (
    "i_sl", "v_sl", "x_sl",
    "i_bl", "v_bl", "x_bl",
    "i_se", "v_se", "x_se",
    "i_be", "v_be", "x_be",
    "m_ch", "p_ch", "v_pst", "x_pst",
)
STATE_UNITS = ("A", "m/s", "m") * 4 + ("kg", "Pa", "m/s", "m")
N_STATES = len(STATE_NAMES)

# Per-valve offsets: valve k's current, velocity and stroke are at 3k + I, 3k + V, 3k + X.
I, V, X = 0, 1, 2
M_CH, P_CH, V_PST, X_PST = 12, 13, 14, 15

INPUT_NAMES = tuple(f"md_{v}" for v in VALVES)  # PWM duty cycles in [0, 1] (IC3)
N_INPUTS = len(INPUT_NAMES)

DIST_NAMES = ("U_sup", "p_sup", "T_sup", "p_amb", "T_amb")
DIST_UNITS = ("V", "Pa", "K", "Pa", "K")
U_SUP, P_SUP, T_SUP, P_AMB, T_AMB = range(5)
D_NOMINAL = np.array([24.0, 9.5e5, 293.0, 1.0e5, 293.0])  # eq. (81)
D_DOMAIN_LO = np.array([16.0, 7.0e5, 233.0, 0.92e5, 233.0])  # IC2
D_DOMAIN_HI = np.array([32.0, 12.0e5, 358.0, 1.08e5, 393.0])

OUTPUT_NAMES = ("i_sl", "i_bl", "i_se", "i_be", "p_ch", "x_pst")  # y = C x, eq. (54)
OUTPUT_STATES = tuple(STATE_NAMES.index(n) for n in OUTPUT_NAMES)

# Everything a sensor frame may carry: the outputs, terminal voltages, valve mass flows,
# chamber temperature, and the disturbances as sensed (supply voltage and pressure).
SIGNAL_NAMES = (
    OUTPUT_NAMES
    + tuple(f"u_term_{v}" for v in VALVES)
    + tuple(f"r_{v}" for v in VALVES)
    + ("T_ch",)
    + DIST_NAMES
)
SIGNAL_UNITS = ("A",) * 4 + ("Pa", "m") + ("V",) * 4 + ("kg/s",) * 4 + ("K",) + DIST_UNITS
N_SIGNALS = len(SIGNAL_NAMES)
