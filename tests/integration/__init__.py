"""Integration tests over a real SocketCAN bus (vcan-marked; run natively or in tests/vm/run-in-vcan-vm)."""
