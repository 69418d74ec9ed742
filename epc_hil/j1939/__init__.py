"""SAE J1939 above the application's frames: NAME and address claim (J1939-81), requests and
transport (J1939-21), diagnostic messages (J1939-73). See docs/can.md."""
