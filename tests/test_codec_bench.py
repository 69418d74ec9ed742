from epc_hil.codec.bench import measure, report


def test_bench_measures_every_piece_with_all_commands_accepted_and_one_frame_per_busiest_period():
    figures = measure(calls=300)
    assert figures["commands_accepted"] == 1.0
    assert figures["frames_in_busiest_period"] == 1
    assert figures["frames_all_at_once"] == 6
    for key in ("receive_command_us", "command_us", "frames_due_busiest_us", "frames_due_all_at_once_us"):
        assert figures[key] > 0.0
    assert figures["cycle_us"] == figures["receive_command_us"] + figures["command_us"] + figures["frames_due_busiest_us"]
    assert "one period's CAN work" in report(figures)
