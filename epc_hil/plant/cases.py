"""The paper's test cases (Section 10, Figs. 4, 5 and 8) and named initial states."""

import dataclasses

import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.plant.profile import Profile
from epc_hil.plant.state import D_NOMINAL, M_CH, N_STATES, P_CH, X_PST


def _state(m_ch: float, p_ch: float, x_pst: float) -> np.ndarray:
    x = np.zeros(N_STATES)  # valves currentless and closed, piston at rest
    x[M_CH], x[P_CH], x[X_PST] = m_ch, p_ch, x_pst
    x.flags.writeable = False
    return x


INITIAL_STATES = {
    "engaged": _state(6.82e-4, 1.0e5, 0.0),  # eq. (80): exhausted chamber, piston at 0
    "disengaged": _state(43.93e-4, 4.0e5, 0.01543),  # eq. (82)
}


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    description: str
    profile: Profile
    x0: np.ndarray
    t_end: float


def _pulses(duties_by_time) -> Profile:
    """A profile at nominal disturbances (eq. 81) from ``[(t_start, (md_sl, md_bl, md_se, md_be))]``."""
    return Profile.from_segments([(t, u, D_NOMINAL) for t, u in duties_by_time])


def _valve_case(name, valves_on, t_on, t_off, t_end, x0, what):
    u = tuple(1.0 if k in valves_on else 0.0 for k in range(4))
    profile = _pulses([(0.0, (0.0,) * 4), (t_on, u), (t_off, (0.0,) * 4)])
    return Case(name, what, profile, INITIAL_STATES[x0], t_end)


CASES = {c.name: c for c in (
    # Fig. 4: load valves at 100 % from 0.05 s to 0.25 s, from the engaged state.
    _valve_case("disengage-sl", (0,), 0.05, 0.25, 0.7, "engaged", "small load valve, 200 ms"),
    _valve_case("disengage-bl", (1,), 0.05, 0.25, 0.7, "engaged", "big load valve, 200 ms"),
    _valve_case("disengage-both", (0, 1), 0.05, 0.25, 0.7, "engaged", "both load valves, 200 ms"),
    # Fig. 5: exhaust valves at 100 % from 0.05 s to 0.85 s, from state (82).
    _valve_case("engage-se", (2,), 0.05, 0.85, 1.4, "disengaged", "small exhaust valve, 800 ms"),
    _valve_case("engage-be", (3,), 0.05, 0.85, 1.4, "disengaged", "big exhaust valve, 800 ms"),
    _valve_case("engage-both", (2, 3), 0.05, 0.85, 1.4, "disengaged", "both exhaust valves, 800 ms"),
    # Fig. 8 gives only the plot: a chosen disengage, hold, engage sequence with pulses, as a
    # controller would run it (fast fill, pulsed top-up, hold for the shift, fast then slow
    # release to the touch point, PWM creep through the slip range, final release).
    Case("gearshift", "disengage, hold for the shift, engage in stages", _pulses([
        (0.0, (0.0, 0.0, 0.0, 0.0)),
        (0.05, (1.0, 1.0, 0.0, 0.0)),
        (0.25, (0.0, 0.0, 0.0, 0.0)),
        (0.30, (1.0, 0.0, 0.0, 0.0)),
        (0.34, (0.0, 0.0, 0.0, 0.0)),
        (0.65, (0.0, 0.0, 1.0, 1.0)),
        (0.85, (0.0, 0.0, 0.0, 0.0)),
        (0.88, (0.0, 0.0, 0.6, 0.0)),
        (1.10, (0.0, 0.0, 1.0, 1.0)),
        (1.55, (0.0, 0.0, 0.0, 0.0)),
    ]), INITIAL_STATES["engaged"], 1.6),
)}


def initial_state(name: str) -> np.ndarray:
    """The named initial state (``INITIAL_STATES``); an unknown name is the user's error."""
    try:
        return INITIAL_STATES[name]
    except KeyError:
        raise ConfigError(f"initial state {name!r}: not one of {', '.join(INITIAL_STATES)}") from None
