"""The device layer: the firmware's logic in Python (command FIFO; the state machine comes later).

It speaks the serial protocol of :mod:`spmctl.protocol` (spec: docs/protocol.md).
"""

from spmctl.device.fifo import CommandFifo, FifoSettings, PopResult, PushResult

__all__ = ["CommandFifo", "FifoSettings", "PopResult", "PushResult"]
