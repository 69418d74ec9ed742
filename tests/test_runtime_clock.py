import time

import numpy as np
import pytest

from epc_hil.runtime.clock import RealTimeClock, VirtualClock
from epc_hil.runtime.summary import Histogram

pytestmark = pytest.mark.wallclock  # the real-time clock's tests sleep and read the time


def test_virtual_clock_jumps_to_each_deadline_and_is_never_late():
    clock = VirtualClock(0.002)
    for k in range(5):
        assert clock.now() == pytest.approx(0.002 * k)
        assert clock.wait() == 0.0
        assert clock.done() is False
    assert clock.now() == pytest.approx(0.010)
    assert clock.overruns == 0


def test_real_time_clock_wakes_at_the_deadline_not_before():
    clock = RealTimeClock(0.002)
    for _ in range(10):
        lateness = clock.wait()
        assert lateness >= 0.0
        clock.done()
    # Ten deadlines 2 ms apart: the tenth wake-up is 18 ms after the start at the earliest.
    assert clock.now() >= 0.018


def test_overrun_is_counted_and_the_grid_skips_ahead_instead_of_bursting():
    clock = RealTimeClock(0.001)
    clock.wait()
    time.sleep(0.0045)  # the work of one period takes four and a half
    assert clock.done() is True
    assert clock.overruns == 1
    assert clock.skipped >= 4
    # The next deadline lies ahead: the next wait really waits instead of returning late.
    ahead = clock.deadline - clock.now()
    assert 0.0 < ahead <= 0.001


def test_histogram_percentiles_to_one_microsecond():
    h = Histogram()
    for k in range(1, 1001):
        h.add(k * 1e-6)  # 1 us .. 1000 us
    assert h.percentile(50) == pytest.approx(500e-6, abs=1.01e-6)
    assert h.percentile(99) == pytest.approx(990e-6, abs=1.01e-6)
    assert h.max == pytest.approx(1000e-6)


def test_histogram_bins_batches_as_it_would_one_sample_at_a_time():
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.uniform(-1e-5, 2e-3, 2 * Histogram.BATCH + 17), [0.5, 0.0, 1e-6]])
    h = Histogram(span=0.001)
    for v in values:
        h.add(float(v))
    expected = np.zeros_like(h.counts)
    for v in values:
        expected[min(int(max(v, 0.0) / Histogram.RESOLUTION), len(expected) - 1)] += 1
    assert h.n == len(values) and (h.counts == expected).all() and h.max == 0.5


def test_histogram_keeps_the_exact_maximum_beyond_its_span():
    h = Histogram(span=0.001)
    h.add(0.5)
    h.add(1e-6)
    assert h.max == 0.5
    assert h.percentile(100) == 0.5


def test_real_time_clock_maps_a_receive_stamp_by_its_age():
    clock = RealTimeClock(0.001)
    time.sleep(0.01)
    arrival = clock.arrival()
    assert arrival(time.time()) == pytest.approx(clock.now(), abs=0.002)
    assert arrival(time.time() - 0.5) == pytest.approx(clock.now() - 0.5, abs=0.002)


def test_virtual_clock_maps_a_stamp_to_the_period_it_arrived_in():
    clock = VirtualClock(0.001)
    stamps = []
    for _ in range(3 * VirtualClock.HISTORY):
        clock.wait()
        stamps.append(time.time())  # between reaching deadline k and reaching k + 1
        clock.done()
    arrival = clock.arrival()
    k = 3 * VirtualClock.HISTORY - 10
    assert arrival(stamps[k]) == pytest.approx((k + 1) * 0.001)
    assert arrival(stamps[-1]) == pytest.approx(clock.now())  # after the last deadline: the next
    assert arrival(stamps[0]) == pytest.approx(VirtualClock.HISTORY * 0.001)  # older than kept: held at the oldest
