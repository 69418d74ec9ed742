"""Expectations watched sample by sample, each ending in a verdict with the time and the
values that decided it. No trace is kept: a run of any length costs the same memory."""

import math
from dataclasses import dataclass, field

from epc_hil.scenarios.format import Expectation
from epc_hil.scenarios.variables import Sample

_EPS = 1e-9  # s: sample times are sums of periods


@dataclass
class Verdict:
    name: str
    kind: str
    condition: str
    passed: bool
    t: float | None  # the instant that decided it (None: no sample decided it)
    values: dict[str, float] = field(default_factory=dict)
    detail: str = ""
    # How far from the other verdict: for always and never, the condition's margin at the
    # closest sample (its units; <= 0 where it failed); for eventually, the time left before
    # the deadline when it came true (s; negative: that late, within the window). None where
    # no sample measured it.
    margin: float | None = None


# What a sample inside the window does in the common case, by the monitor's kind and phase:
# the lines after the condition's own code (``Condition.function``; ``{holds}``, ``{margin}``,
# ``{values}`` are its results, ``mon`` the monitor). Any other case (a NaN, the verdict, a
# deadline passed) goes to ``Monitor._take``, which decides and moves on to the next phase.
_WATCH = {
    # always and never: the closest approach kept, until the condition breaks
    "always": """\
    mon.samples += 1
    if not {holds}:
        return mon._take(s.t, {holds}, {margin}, ({values}))
    closest = mon.closest
    if closest is None or {margin} < closest[0]:
        mon.closest = ({margin}, s.t, ({values}))
    return True
""",
    "never": """\
    mon.samples += 1
    if {holds} or {margin} != {margin}:
        return mon._take(s.t, {holds}, {margin}, ({values}))
    closest = mon.closest
    if closest is None or -{margin} < closest[0]:
        mon.closest = (-{margin}, s.t, ({values}))
    return True
""",
    # eventually, until it comes true: the last sample kept for a verdict at the deadline
    "eventually": """\
    mon.samples += 1
    if {holds} or {margin} != {margin} or s.t > mon._deadline:
        return mon._take(s.t, {holds}, {margin}, ({values}))
    mon.last = (s.t, ({values}))
    return True
""",
    # eventually with hold, once it came true: until it turns false again
    "held": """\
    mon.samples += 1
    if not {holds}:
        return mon._take(s.t, {holds}, {margin}, ({values}))
    return True
""",
}


class Monitor:
    """Watches one expectation; ``feed`` every sample, ``finish`` at the end of the run.

    The window opens ``start`` seconds after the anchor event fired (or after 0) and lasts
    ``span`` seconds or to ``end``, the end of the scenario; a run stopped before the window
    closed (the plant left its domain, say) fails it, and so does a sample where the condition
    is undefined (reads a NaN). ``always`` fails at the first sample where the
    condition is false, ``never`` at the first where it is true; ``eventually`` passes at the
    first sample, no later than ``within`` after the window opens, where it is true (and with
    ``hold`` fails if it turns false again before the window closes).

    ``feed`` is ``anchor`` (when the anchor changed), the window's test and ``watch``: a caller
    that keeps track of the anchor and the window itself (the engine) calls ``watch`` with the
    samples inside ``t_first`` .. ``t_last`` only. ``watch`` is one generated function per phase:
    the condition's code and what the sample does to the monitor.
    """

    def __init__(self, exp: Expectation, end: float):
        self.exp, self.end = exp, end
        self.verdict: Verdict | None = None  # set once decided
        # The window of the anchor last seen, kept while the anchor stays: when it opens, the
        # first and the last sample time inside it (none while the anchor event has not fired),
        # and the last time an eventually may come true in time.
        self._opens, self.t_first, self.t_last, self._deadline = 0.0, math.inf, -math.inf, math.inf
        self.samples = 0
        # (margin, t, values) and (t, values): the values of condition.names, in that order
        self.closest: tuple[float, float, tuple] | None = None
        self.became_true: tuple[float, tuple] | None = None
        self.last: tuple[float, tuple] | None = None
        self.overdue: float | None = None  # the deadline an eventually missed
        self.watch = exp.condition.function(_WATCH[exp.kind], mon=self)
        self._held = exp.condition.function(_WATCH["held"], mon=self) if exp.hold else None
        self.anchor(None)

    def _decide(self, passed: bool, t, values, detail: str, margin: float | None = None):
        e = self.exp
        values = dict(zip(e.condition.names, values)) if values else {}
        self.verdict = Verdict(e.name, e.kind, e.condition.text, passed, t, values, detail, margin)

    def _window(self, anchor: float | None) -> tuple[float, float] | None:
        if self.exp.after is not None and anchor is None:
            return None
        opens = (anchor or 0.0) + self.exp.start
        return opens, opens + self.exp.span if self.exp.span is not None else self.end

    def anchor(self, anchor: float | None) -> None:
        """The ``after`` event fired at ``anchor`` (None: not yet): the window from then on."""
        self._anchor = anchor
        window = self._window(anchor)
        if window is None:
            self.t_first, self.t_last = math.inf, -math.inf
        else:
            self._opens, closes = window
            self.t_first, self.t_last = self._opens - _EPS, closes + _EPS
            if self.exp.within is not None:
                self._deadline = self._opens + self.exp.within + _EPS

    @property
    def listening(self) -> bool:
        """Whether a later sample may still change the verdict: undecided, or an eventually
        past its deadline that still measures how late it came true."""
        return self.verdict is None or self.overdue is not None

    def feed(self, sample: Sample, anchor: float | None) -> bool:
        """Take the sample at ``sample.t``, ``anchor`` the time the ``after`` event fired (None:
        not yet); whether the monitor is still ``listening``."""
        if anchor != self._anchor:
            self.anchor(anchor)
        if self.t_first <= sample.t <= self.t_last:
            return self.watch(sample)
        return self.listening

    def _take(self, t: float, holds: bool, margin: float, values: tuple) -> bool:
        """A sample inside the window that ``watch`` does not settle by itself; whether the
        monitor is still listening."""
        # The values of the condition's variables (in ``condition.names`` order) come along:
        # kept as they are, made a dict only for the verdict, since most are replaced by later ones.
        kind = self.exp.kind
        if margin != margin:
            # A NaN reading decides nothing in the ECU's favour: the expectation fails on it.
            self._decide(False, t, values, f"undefined (a NaN value) at {t:.4f} s")
        elif kind != "eventually":
            violated = holds if kind == "never" else not holds
            margin = -margin if kind == "never" else margin
            if violated:
                verb = "true" if kind == "never" else "false"
                self._decide(False, t, values, f"{verb} at {t:.4f} s", margin)
            elif self.closest is None or margin < self.closest[0]:
                self.closest = (margin, t, values)
        elif self.became_true is None:
            opens = self._opens
            if holds and t <= self._deadline:
                self.became_true = (t, values)
                if not self.exp.hold:
                    self._decide(True, t, values, f"true at {t:.4f} s, {t - opens:.4f} s after "
                                 f"{self._origin(opens)}", opens + self.exp.within - t)
                else:
                    self.watch = self._held
            elif t > self._deadline:
                self.overdue = opens + self.exp.within
                self._decide(False, self.last[0] if self.last else t, self.last[1] if self.last else values,
                             f"still false at the deadline, {self.exp.within:g} s after {self._origin(opens)}")
                if holds:
                    self.verdict.margin, self.overdue = self.overdue - t, None
            else:
                self.last = (t, values)
        elif not holds:
            t1 = self.became_true[0]
            self._decide(False, t, values, f"true at {t1:.4f} s but false again at {t:.4f} s")
        if self.verdict is not None:
            self.watch = self._late if self.overdue is not None else self._decided
        return self.listening

    def _late(self, sample: Sample) -> bool:
        """An eventually past its deadline: a missed deadline still measures how late the
        condition came true, the failure's margin (negative, s)."""
        if self.exp.condition.holds(sample):
            self.verdict.margin, self.overdue = self.overdue - sample.t, None
            self.watch = self._decided
            return False
        return True

    def _decided(self, sample: Sample) -> bool:
        return False

    def _origin(self, opens: float) -> str:
        if self.exp.after is None:
            return f"the window opened ({opens:.4f} s)"
        return f"{self.exp.after!r}" + (f" + {self.exp.start:g} s" if self.exp.start else "")

    def finish(self, t_end: float, anchor: float | None) -> Verdict:
        if self.verdict is not None:
            return self.verdict
        window = self._window(anchor)
        if window is None:
            self._decide(False, None, None, f"event {self.exp.after!r} never happened")
            return self.verdict
        opens, closes = window
        if self.samples == 0:
            self._decide(False, None, None, f"the run ended ({t_end:.4f} s) before the window opened ({opens:.4f} s)")
        elif self.exp.kind == "eventually" and self.became_true is None:
            t, values = self.last
            self._decide(False, t, values, f"never true before the run ended ({t_end:.4f} s)")
        elif t_end < closes - _EPS:
            self._decide(False, t_end, None, f"the run ended ({t_end:.4f} s) before the window closed ({closes:.4f} s)")
        elif self.exp.kind == "eventually":
            t, values = self.became_true
            self._decide(True, t, values, f"true at {t:.4f} s, {t - opens:.4f} s after {self._origin(opens)}, and held",
                         opens + self.exp.within - t)
        else:
            _, t, values = self.closest
            end = min(closes, t_end)
            self._decide(True, t, values,
                         f"held from {opens:.4f} s to {end:.4f} s ({self.samples} samples), closest at {t:.4f} s",
                         self.closest[0])
        return self.verdict
