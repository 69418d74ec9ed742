"""Properties of the receive path over any frame Hypothesis can make: it never raises, every
frame is counted once, and the duties handed to the plant always lie in [0, 1]."""

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from epc_hil.codec import EcuCodec, PlantCodec, load
from epc_hil.codec.database import DEFAULT_DBC, DEFAULT_MAPPING
from epc_hil.codec.frames import OUTCOMES

MATRIX = load()
COMMAND_ID = MATRIX.messages["EPC_ValveCmd"].frame_id
E2E = MATRIX.messages["EPC_ValveCmd"].e2e
PROPERTIES = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Identifiers near ours (our PGNs from any address, wider than 29 bits) and anywhere else.
identifiers = st.one_of(
    st.sampled_from([COMMAND_ID, COMMAND_ID | 1 << 29, COMMAND_ID & 0x7FF, 0x18FF30F9, 0x18FF2F8C]),
    st.builds(lambda pgn_of, sa: (pgn_of & ~0xFF) | sa, st.sampled_from([COMMAND_ID, 0x18FF30F9, 0x0CEF1003]),
              st.integers(0, 255)),
    st.integers(0, (1 << 32) - 1),
)


@st.composite
def frames(draw):
    is_fd = draw(st.booleans())
    data = draw(st.binary(min_size=0, max_size=64 if is_fd else 8))
    if draw(st.booleans()) and len(data) == 8:  # a valid CRC and counter more often than by chance
        data = bytearray(data)
        E2E.seal(data, draw(st.integers(0, E2E.modulus - 1)))
    return can.Message(arbitration_id=draw(identifiers), is_extended_id=draw(st.booleans()), data=bytes(data),
                       is_fd=is_fd, is_remote_frame=draw(st.booleans()) and not is_fd,
                       is_error_frame=draw(st.integers(0, 20)) == 0, check=False)


@PROPERTIES
@given(st.lists(frames(), min_size=1, max_size=40))
def test_any_frames_are_each_counted_once_and_never_raise(batch):
    plant = PlantCodec(MATRIX)
    for k, msg in enumerate(batch):
        plant.receive(msg, k * 1e-3)
        duties, _ = plant.command(k * 1e-3)
        assert np.all((0.0 <= duties) & (duties <= 1.0))
    assert sum(plant.counts.values()) == len(batch)
    assert set(plant.counts) == set(OUTCOMES)


@pytest.fixture(scope="module")
def clamping_matrix(tmp_path_factory):
    """MD_SL without a DBC range (raw 0..4095 decodes to 0..102.375 %) and clamp = true."""
    path = tmp_path_factory.mktemp("clamp")
    dbc, mapping = path / "m.dbc", path / "m.toml"
    dbc.write_text(DEFAULT_DBC.read_text().replace("16|12@1+ (0.025,0) [0|100]", "16|12@1+ (0.025,0) [0|0]"))
    mapping.write_text(DEFAULT_MAPPING.read_text().replace('signal = "MD_SL", unit = "%", scale = 100.0',
                                                           'signal = "MD_SL", unit = "%", scale = 100.0, clamp = true'))
    matrix = load(dbc, mapping)
    assert (matrix.inputs[0].field.raw_hi, matrix.inputs[0].raw_hi) == (4095, 4000)
    return matrix


@PROPERTIES
@given(st.binary(min_size=7, max_size=7), st.integers(0, E2E.modulus - 1))
def test_any_sealed_payload_of_a_clamping_matrix_gives_duties_in_0_1(clamping_matrix, tail, counter):
    plant = PlantCodec(clamping_matrix)
    data = bytearray(b"\0" + tail)
    E2E.seal(data, counter)
    plant.receive(can.Message(arbitration_id=COMMAND_ID, is_extended_id=True, data=data), 0.0)
    assert plant.receiver.last_outcome in ("ok", "clamped")
    duties, timed_out = plant.command(0.0)
    assert not timed_out and np.all((0.0 <= duties) & (duties <= 1.0))


@PROPERTIES
@given(st.floats(0.0, 1.0), st.integers(0, 64))
def test_a_command_as_a_can_fd_frame_or_with_a_wider_identifier_is_not_a_command(duty, wide):
    plant, ecu = PlantCodec(MATRIX), EcuCodec(MATRIX)
    (frame,) = ecu.command_frames(np.full(4, duty))
    fd = can.Message(arbitration_id=frame.arbitration_id, is_extended_id=True, data=frame.data, is_fd=True)
    wider = can.Message(arbitration_id=frame.arbitration_id | (1 + wide) << 29, is_extended_id=True,
                        data=frame.data, check=False)
    for msg in (fd, wider):
        plant.receive(msg, 0.0)
        assert plant.receiver.last_outcome == "unknown_id"
    assert plant.command(0.0)[1]  # still no command
    plant.receive(frame, 0.0)
    assert plant.receiver.last_outcome == "ok"
