"""Hardware-in-the-loop emulator of an electro-pneumatic clutch actuator on CAN."""

__version__ = "0.1.0"
