import csv

import can
import numpy as np
import pytest

from epc_hil.errors import ConfigError
from epc_hil.plant.state import D_NOMINAL, N_STATES
from epc_hil.runtime.log import FrameLog, PlantTrace


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_frames_read_back_with_python_can_in_order_with_direction_and_time(tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    log = FrameLog(path)
    sent = [
        can.Message(arbitration_id=0x18FF108C + k, data=bytes([k, 2 * k, 255]), is_extended_id=True)
        for k in range(20)
    ]
    for k, msg in enumerate(sent):
        log.write(msg, 1_700_000_000.0 + 0.001 * k, is_rx=k % 2 == 0)
    log.close()
    back = list(can.LogReader(path))
    assert [m.arbitration_id for m in back] == [m.arbitration_id for m in sent]
    assert [bytes(m.data) for m in back] == [bytes(m.data) for m in sent]
    assert back[5].timestamp - back[0].timestamp == pytest.approx(0.005, abs=1e-5)
    if suffix != ".log":  # the candump format does not record the direction
        assert [m.is_rx for m in back] == [k % 2 == 0 for k in range(20)]


def test_an_unknown_log_suffix_is_a_config_error_naming_the_file(tmp_path):
    with pytest.raises(ConfigError, match="run.xyz"):
        FrameLog(tmp_path / "run.xyz")


def test_plant_trace_samples_at_its_own_rate_with_units_in_the_header(tmp_path):
    path = tmp_path / "trace.csv"
    trace = PlantTrace(path, interval=0.010)
    x, u = np.arange(N_STATES, dtype=float), np.array([0.5, 0, 0, 0])
    for k in range(100):
        trace.sample(0.001 * k, x, u, D_NOMINAL)
    trace.close()
    rows = list(csv.reader(open(path)))
    assert rows[0][0] == "t [s]" and "p_ch [Pa]" in rows[0] and "md_sl [1]" in rows[0]
    assert [float(r[0]) for r in rows[1:]] == pytest.approx([0.01 * k for k in range(10)])
    assert float(rows[1][rows[0].index("p_ch [Pa]")]) == 13.0
