"""Random frames at the receive path: nothing escapes, everything is accounted for."""

import random

import can
import numpy as np
import pytest

from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.e2e import COUNTER_SYNC
from epc_hil.codec.frames import OUTCOMES
from epc_hil.codec.plant_side import PlantCodec

FRAMES = 100_000


def random_frames(rng: random.Random, plant: PlantCodec, ecu: EcuCodec):
    """Strangers, near misses (our PGNs from any address, any length) and valid commands."""
    known = [box.message.frame_id for box in plant.receiver.inboxes.values()]
    known += [box.arbitration_id for box in plant.transmitter.outboxes.values()]
    e2e = plant.matrix.messages["EPC_ValveCmd"].e2e
    for k in range(FRAMES):
        kind = rng.random()
        if kind < 0.05:
            frame = ecu.command_frames(np.array([rng.uniform(-0.5, 1.5) for _ in range(4)]))[0]
            if kind < 0.01:  # MD_SL at its raw maximum, beyond the DBC's 100 %: clamped
                data = bytearray(frame.data)
                data[2], data[3] = 0xFF, data[3] | 0x0F
                e2e.seal(data, e2e.counter(data))
                frame.data = data
            yield frame
            continue
        extended = rng.random() < 0.8
        if kind < 0.5:
            can_id = (rng.choice(known) & ~0xFF) | rng.randrange(256)
        else:
            can_id = rng.getrandbits(29 if extended else 11)
        length = rng.choice([0, 1, 7, 8, 8, 8, 12, 64])
        flags = rng.random()
        yield can.Message(arbitration_id=can_id, is_extended_id=extended or can_id > 0x7FF,
                          data=rng.randbytes(length), dlc=length if length <= 8 else 8,
                          is_remote_frame=flags < 0.01, is_error_frame=0.01 <= flags < 0.02, check=False)


@pytest.mark.slow
def test_hundred_thousand_random_frames_raise_nothing_and_are_all_counted():
    rng = random.Random(20261213)
    plant, ecu = PlantCodec(), EcuCodec()
    for k, msg in enumerate(random_frames(rng, plant, ecu)):
        plant.receive(msg, k * 1e-4)
        duties, _ = plant.command(k * 1e-4)
        assert 0.0 <= duties.min() and duties.max() <= 1.0
    counts = plant.counts
    assert set(counts) == set(OUTCOMES)
    assert sum(counts.values()) == FRAMES
    # the mix reached every outcome, so each path was exercised; counter_sync needs a
    # SyncCounterInit, which the project's matrix does not set
    assert all(counts[k] > 0 for k in OUTCOMES if k != COUNTER_SYNC), counts
