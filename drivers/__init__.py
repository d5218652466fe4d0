"""CAN boundary of the crane assist device.

This package is the only code that touches python-can. It opens buses from
configuration, encodes and decodes frames by their DBC names into typed
dataclasses in SI units, fills and checks the E2E protection (alive counter
and CRC-8), and watches every source for timeouts.
"""
