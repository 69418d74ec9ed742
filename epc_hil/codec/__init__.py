"""The CAN interface: the DBC and mapping, E2E protection, the command timeout, and both bus sides.

``load`` reads a DBC and its mapping into a ``Matrix``; ``PlantCodec`` is the emulator's end
of the bus and ``EcuCodec`` the controller's. See docs/can.md for the matrix itself.
"""

from epc_hil.codec.database import DEFAULT_DBC, DEFAULT_MAPPING, Matrix, load
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import ControlRequest, PlantCodec

__all__ = ["DEFAULT_DBC", "DEFAULT_MAPPING", "ControlRequest", "EcuCodec", "Matrix", "PlantCodec", "load"]
