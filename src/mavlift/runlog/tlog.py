"""Telemetry log (``.tlog``) as QGroundControl and pymavlink write it: for every MAVLink packet, an 8-byte
big-endian timestamp in microseconds (Unix time) followed by the packet's bytes.

Records are collected in memory and reach the OS in one write per ``flush()`` (the bridge flushes every
``Fleet.log_flush_s`` = 50 ms of its loop, and at close), always as whole records: a killed process leaves
a log that parses up to its last complete record and misses at most the last 50 ms of packets. One
``write`` per packet was a system call per MAVLink message, a tenth of the bridge's control step; one per
pass of the receive loop was still one per control step.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append MAVLink packets with timestamps; thread-compatible (one writer per file)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: BinaryIO | None = open(path, "ab", buffering=0)  # noqa: SIM115 - lives as long as the run
        self._buf = bytearray()
        self.records = 0

    def write(self, packet: bytes, t_unix_s: float | None = None) -> None:
        """Queue one record; ``flush`` (or more than 64 KiB queued) hands the queue to the OS."""
        if self._fh is None or not packet:
            return
        t_us = int((time.time() if t_unix_s is None else t_unix_s) * 1e6)
        self._buf += _STAMP.pack(t_us)
        self._buf += packet
        self.records += 1
        if len(self._buf) > 65536:
            self.flush()

    def flush(self) -> None:
        if self._fh is not None and self._buf:
            self._fh.write(self._buf)
            self._buf.clear()

    def close(self) -> None:
        if self._fh is not None:
            self.flush()
            self._fh.close()
            self._fh = None
