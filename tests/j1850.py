"""CRC-8 one bit at a time, straight from its definition, written apart from the project's
codec so that tests hold the codec against an independent reckoning."""


def crc8(data: bytes, polynomial: int, init: int, xorout: int) -> int:
    """A CRC-8, not reflected."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ polynomial) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xorout


def crc8_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850: polynomial 0x1D, initial value 0xFF, final XOR 0xFF (check value 0x4B for b"123456789")."""
    return crc8(data, 0x1D, 0xFF, 0xFF)


def p01_crc(data_id: int, payload: bytes, crc_byte: int = 0) -> int:
    """AUTOSAR E2E profile 1's CRC, data ID mode both, reckoned as the specification chains
    Crc_CalculateCRC8 (CRC-8/SAE-J1850): every call has IsFirstCall = FALSE and so starts from
    its start value XOR 0xFF; the first starts from 0xFF; the result is XORed with 0xFF once more.
    Each call's own final XOR 0xFF cancels against the next call's, so the chain is the plain
    polynomial division from 0 without a final XOR, over low byte, high byte, then the payload
    without the CRC byte."""
    crc = 0xFF
    for part in (bytes([data_id & 0xFF]), bytes([data_id >> 8]), payload[:crc_byte] + payload[crc_byte + 1:]):
        crc = crc8(part, 0x1D, crc ^ 0xFF, 0xFF)
    return crc ^ 0xFF
