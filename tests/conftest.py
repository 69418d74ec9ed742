"""Where the `vcan` tests run, and what happens to them when no vcan0 exists.

A missing vcan0 fails them rather than skipping them, so a green run always means they ran;
EPC_HIL_SKIP_VCAN=1 skips them on request.
"""

import os
import platform
from pathlib import Path

import pytest

VCAN_CHANNEL = "vcan0"
ARPHRD_CAN = 280  # link type of CAN interfaces (linux/if_arp.h)

NO_VCAN = (
    f"no SocketCAN {VCAN_CHANNEL} here: run them through scripts/vcan-run, "
    "or set EPC_HIL_SKIP_VCAN=1 to skip them explicitly"
)
SKIPPED = "EPC_HIL_SKIP_VCAN=1 asks to skip the vcan tests"


def _vcan_present():
    link_type = Path("/sys/class/net", VCAN_CHANNEL, "type")
    return link_type.exists() and int(link_type.read_text()) == ARPHRD_CAN


def _kernel():
    cpuinfo = Path("/proc/cpuinfo")
    uml = cpuinfo.exists() and "User Mode Linux" in cpuinfo.read_text()
    return f"{'User-Mode Linux' if uml else 'host kernel'} {platform.release()}"


def _skip_requested():
    return os.environ.get("EPC_HIL_SKIP_VCAN") == "1"


def pytest_report_header(config):
    if _skip_requested():
        where = "skipped (EPC_HIL_SKIP_VCAN=1)"
    elif _vcan_present():
        where = f"{VCAN_CHANNEL} on {_kernel()}"
    else:
        where = f"no {VCAN_CHANNEL} on {_kernel()}, run them through scripts/vcan-run"
    return f"vcan tests: {where}"


def pytest_runtest_setup(item):
    if item.get_closest_marker("vcan") is None:
        return
    if _skip_requested():
        pytest.skip(SKIPPED)
    if not _vcan_present():
        pytest.fail(NO_VCAN, pytrace=False)


@pytest.fixture
def vcan_channel():
    """The SocketCAN channel of the `vcan` tests."""
    return VCAN_CHANNEL
