"""The fail-safe is timed from a command's arrival, whatever backlog a flood builds."""

import pytest

from epc_hil.runtime.flood import virtual_flood


def test_under_a_backlog_the_valves_switch_off_at_most_a_period_after_the_command_timeout():
    # 300 unknown frames a period against 256 read: the backlog grows by 44 frames a period,
    # so the last command waits 34 ms in it, within the timeout: the valves are still on.
    r = virtual_flood(junk_per_period=300, alive=0.2)
    assert r["on_when_silenced"] and r["off_after_s"] is not None
    assert r["frames_in"]["ok"] == 40  # every command was read
    assert r["command_timeout"] < r["off_after_s"] <= r["command_timeout"] + r["period"] + 1e-9
