"""Everything that touches CAN: the DBC wire format, codecs, bus opening, vcan set-up, bus load."""
