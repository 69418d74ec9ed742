"""A frame whose values repeat the last one's is neither packed nor decoded again: what goes out
and what comes in is what packing and decoding it afresh gives, clamps counted in every frame."""

import numpy as np
import pytest

from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import PlantCodec


def forget(node):
    """Make ``node`` forget the frames it last packed and decoded: its next ones are worked out in full."""
    for box in node.transmitter.outboxes.values():
        box.encoded = (None, (0, 0))
    for box in node.receiver.inboxes.values():
        box.decoded = None


@pytest.mark.parametrize("sender, receiver, pool", [
    (EcuCodec, PlantCodec, [[0.0] * 4, [1.0, 0.0, 0.0, 0.0], [0.7, 0.7, 0.0, 0.0], [1.5, -0.2, 0.0, 0.0]]),
    (PlantCodec, EcuCodec, [[2e5, 0.01, 300.0, 0.5], [2e5, 0.01, 300.0, 0.5], [-1e6, 1.0, 1e4, -50.0]]),
], ids=["commands", "sensors"])
def test_repeated_values_give_the_frames_values_outcomes_and_clamp_counts_of_working_each_out(sender, receiver, pool):
    rng = np.random.default_rng(5)
    tx, tx_full = sender(), sender()  # the second forgets before each frame
    rx, rx_full = receiver(), receiver()
    repeats = 0
    for k in range(400):
        t = k * 1e-3
        for name, box in tx.transmitter.outboxes.items():
            n = len(box.bindings)
            values = [pool[rng.integers(len(pool))][j % 4] for j in range(n)] if rng.random() < 0.2 \
                else [pool[0][j % 4] for j in range(n)]  # mostly the same values
            repeats += values == box.encoded[0]
            forget(tx_full)
            frame = tx.transmitter.encode(box, list(values), t)
            full = tx_full.transmitter.encode(tx_full.transmitter.outboxes[name], list(values), t)
            assert (frame.arbitration_id, bytes(frame.data)) == (full.arbitration_id, bytes(full.data))
            if rng.random() < 0.1:  # a frame from elsewhere, its first signal's raw value beyond its range
                tampered(frame, box)
                tampered(full, box)
            forget(rx_full)
            got, got_full = rx.receiver.receive(frame, t), rx_full.receiver.receive(full, t)
            assert rx.receiver.last_outcome == rx_full.receiver.last_outcome
            assert (got is None) == (got_full is None)
            if got is not None:
                assert got[1] == got_full[1]
    assert repeats > 200
    assert tx.transmitter.clamped_by == tx_full.transmitter.clamped_by and tx.transmitter.clamped > 0
    assert rx.counts == rx_full.counts and rx.counts["clamped"] > 0


def tampered(frame, box):
    """``frame`` with every bit of ``box``'s first signal set, sealed again with its counter."""
    field, e2e = box.bindings[0].field, box.message.e2e
    word = int.from_bytes(frame.data, "big" if field.big_endian else "little") | field.place(-1)
    payload = bytearray(word.to_bytes(len(frame.data), "big" if field.big_endian else "little"))
    e2e.seal(payload, e2e.counter(frame.data))
    frame.data = payload


def test_a_frame_whose_counter_and_crc_alone_moved_on_is_not_decoded_again():
    ecu, plant = EcuCodec(), PlantCodec()
    (box,) = ecu.transmitter.outboxes.values()
    first = plant.receiver.receive(ecu.transmitter.encode(box, [0.5, 0.0, 0.0, 0.0], 0.0), 0.0)[1]
    again = plant.receiver.receive(ecu.transmitter.encode(box, [0.5, 0.0, 0.0, 0.0], 0.005), 0.005)[1]
    other = plant.receiver.receive(ecu.transmitter.encode(box, [0.5, 0.0, 0.0, 0.25], 0.01), 0.01)[1]
    assert again is first and other == (0.5, 0.0, 0.0, 0.25)
    assert plant.counts["ok"] == 3


def test_a_values_list_changed_after_its_frame_went_out_is_packed_again():
    ecu, plant = EcuCodec(), PlantCodec()
    (box,) = ecu.transmitter.outboxes.values()
    values = [0.5, 0.0, 0.0, 0.0]
    ecu.transmitter.encode(box, values, 0.0)
    values[0] = 0.25
    _, decoded = plant.receiver.receive(ecu.transmitter.encode(box, values, 0.005), 0.005)
    assert decoded == (0.25, 0.0, 0.0, 0.0)


def test_a_command_repeating_the_last_one_after_a_reset_gives_its_duties_again():
    ecu, plant = EcuCodec(), PlantCodec()
    duties = [0.5, 0.25, 0.0, 0.75]
    for k in range(3):
        for frame in ecu.command_frames(np.array(duties), k * 5e-3):
            plant.receive(frame, k * 5e-3)
    assert plant.command(0.011)[0].tolist() == duties
    plant.reset()  # a power cycle: no command until the next frame
    assert plant.command(0.012)[0].tolist() == [0.0] * 4
    for frame in ecu.command_frames(np.array(duties), 0.015):  # the same values again
        plant.receive(frame, 0.015)
    u, timed_out = plant.command(0.016)
    assert u.tolist() == duties and not timed_out
