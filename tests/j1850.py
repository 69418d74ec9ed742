"""CRC-8 SAE J1850 one bit at a time, straight from its definition, written apart from the
project's table-driven codec so that tests hold the codec against an independent reckoning."""


def crc8_j1850(data: bytes) -> int:
    """Polynomial 0x1D, initial value 0xFF, final XOR 0xFF (check value 0x4B for b"123456789")."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF
