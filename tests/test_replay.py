"""``epc-hil replay``: a log the project records itself (the emulator, with its parameters or
perturbed ones, playing the real actuator) played back into the model and compared; damaged
logs are counted and reported, never fatal."""

import json
import math

import can
import pytest

from epc_hil.cli import main
from epc_hil.codec import EcuCodec
from epc_hil.plant.params import load_params
from epc_hil.plant.state import OUTPUT_NAMES
from tests.test_runtime_loop import Bench, duties

PROFILE = ((0.0, duties()), (0.05, duties(md_sl=1.0)), (0.35, duties()), (0.45, duties(md_se=1.0)))
DURATION = 0.7


def record(path, channel, params=None):
    """A bench log: an ECU's commands and the actuator's frames, on the virtual clock."""
    bench = Bench(channel, log=path, params=params)
    try:
        for k in range(round(DURATION / 1e-3)):
            t = k * 1e-3
            bench.step(next(u for t0, u in reversed(PROFILE) if t >= t0 - 1e-9))
    finally:
        bench.close()
    return path


def replay(tmp_path, log, *extra):
    out = tmp_path / "result.json"
    code = main(["replay", str(log), "--compare", "--json", str(out), "--log", str(tmp_path / "model.blf"),
                 "--trace", str(tmp_path / "model.csv"), *extra])
    assert code == 0
    return json.loads(out.read_text())[str(log)]


def frames(path, rx):
    return [m for m in can.LogReader(path) if m.is_rx == rx]


def test_a_log_of_the_model_itself_is_reproduced_frame_for_frame(tmp_path, capsys):
    log = record(tmp_path / "bench.blf", "replay-same")
    result = replay(tmp_path, log)
    # The model's frames are the recorded actuator's, byte for byte and at the same instants.
    recorded, model = frames(log, rx=False), frames(tmp_path / "model.blf", rx=False)
    # Both end in the status frames that say Stopped, the recording's at the end of its last
    # period, the model's one boundary later, at the log's last frame (that very frame).
    assert len(model) == len(recorded) + 1 > 300
    for a, b in zip(recorded[:-2], model):
        assert (a.arbitration_id, bytes(a.data)) == (b.arbitration_id, bytes(b.data))
        assert b.timestamp == pytest.approx(a.timestamp, abs=1e-9)
    assert result["errors"]["partial"] < 1e-12  # the same values; instants read back from the BLF to 1 ns
    assert set(result["errors"]["outputs"]) == set(OUTPUT_NAMES)
    assert result["counts"]["out_of_order"] == 0 and result["counts"]["unreadable"] == 0
    assert result["summary"]["command_timeouts"] == 0
    out = capsys.readouterr().out
    assert "Errors (%) of the model against the recorded sensor frames" in out
    assert "i_sl    i_bl    i_se    i_be    p_ch   x_pst  partial" in out
    assert (tmp_path / "model.csv").read_text().startswith("t [s],")


def test_a_perturbed_actuator_shows_its_error_where_the_parameter_acts(tmp_path, capsys):
    base = load_params()
    actuator = base.replace(R_sx=base.values["R_sx"] * 1.15)  # small valves' coils 15 % hotter
    log = record(tmp_path / "bench.asc", "replay-perturbed", actuator)
    plot = tmp_path / "overlay.png"
    e = replay(tmp_path, log, "--plot", str(plot))["errors"]["outputs"]
    # A driven small valve's plateau current U/R is 1.15 times the recording's in the model: a
    # difference of 0.15 of the recorded current over the fraction f of the span it is driven,
    # normalised by the mean recorded current, f times the plateau: 0.15 / sqrt(f), give or
    # take the rise and fall. The big valves, never driven, carry no current in either.
    for valve, (on, off) in (("sl", (0.05, 0.35)), ("se", (0.45, DURATION))):
        assert e[f"i_{valve}"] == pytest.approx(0.15 / math.sqrt((off - on) / DURATION), rel=0.1)
    assert e["i_bl"] == 0.0 and e["i_be"] == 0.0
    assert 0.0 < e["p_ch"] < e["i_sl"]
    assert plot.stat().st_size > 10_000


def damage(source, target):
    """The log with a bad CRC in commands and sensor frames, a 100 ms gap in the commands and
    frames of the wrong length, written as a candump .log."""
    ecu = EcuCodec()
    command_id = next(iter(ecu.transmitter.outboxes.values())).arbitration_id
    out, counts = [], {"crc": 0, "gap": 0, "length": 0, "sensor_crc": 0}
    commands = sensors = 0
    for msg in can.LogReader(source):
        if msg.arbitration_id == command_id:
            commands += 1
            if 0.20 <= msg.timestamp < 0.30:
                counts["gap"] += 1
                continue
            if commands % 7 == 3:
                msg.data[0] ^= 0xFF
                counts["crc"] += 1
            elif commands % 11 == 5:
                msg.data, msg.dlc = msg.data[:6], 6
                counts["length"] += 1
        else:
            sensors += 1
            if sensors % 13 == 0:
                msg.data[0] ^= 0x5A
                counts["sensor_crc"] += 1
        out.append(msg)
    with can.Logger(target) as writer:
        for msg in out:
            writer.on_message_received(msg)
    return counts


def test_a_damaged_log_is_counted_and_reported_never_fatal(tmp_path, capsys):
    log = record(tmp_path / "bench.blf", "replay-damaged")
    damaged = tmp_path / "damaged.log"
    made = damage(log, damaged)
    assert all(made.values())
    result = replay(tmp_path, damaged)
    s = result["summary"]["frames_in"]
    assert s["crc_error"] == made["crc"] and s["wrong_length"] == made["length"]
    assert result["recorded"]["crc_error"] == made["sensor_crc"]
    assert result["summary"]["command_timeouts"] == 1  # the 100 ms gap, longer than the 50 ms timeout
    gaps = result["gaps"]["EPC_ValveCmd"]
    assert gaps["count"] == 1 and gaps["longest"] == pytest.approx(0.1, abs=0.012)
    assert result["errors"]["partial"] > 0.0  # the valves closed during the gap, the recording's did not
    out = capsys.readouterr().out
    assert f"crc_error {made['sensor_crc']}" in out and "EPC_ValveCmd 1 (longest" in out


def test_a_truncated_log_ends_there_and_says_so(tmp_path, capsys):
    log = record(tmp_path / "bench.blf", "replay-truncated")
    cut = tmp_path / "cut.blf"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    result = replay(tmp_path, cut)
    assert 0 < result["counts"]["frames"] and result["counts"]["unreadable"] == 1
    captured = capsys.readouterr()
    assert f"the log is cut short: {len(data) * 2 // 3} of the {len(data)} bytes" in captured.err
    assert "an unreadable or cut tail" in captured.out and "Traceback" not in captured.err


def test_a_file_that_is_not_a_log_is_refused_before_anything_is_written(tmp_path, capsys):
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    assert main(["replay", str(bad), "--log", str(tmp_path / "m.blf")]) == 1
    assert "notes.txt: not a frame log (.blf, .asc, .log)" in capsys.readouterr().err
    assert not (tmp_path / "m.blf").exists()
