"""Telemetry log (``.tlog``) as QGroundControl and pymavlink write it: for every MAVLink packet, an 8-byte
big-endian timestamp in microseconds (Unix time) followed by the packet's bytes.

The file is opened unbuffered, so each record reaches the OS as it is written: a killed process leaves a
log that parses up to its last complete record.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO


class TlogWriter:
    """Append MAVLink packets with timestamps; thread-compatible (one writer per file)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: BinaryIO | None = open(path, "ab", buffering=0)  # noqa: SIM115 - lives as long as the run
        self.records = 0

    def write(self, packet: bytes, t_unix_s: float | None = None) -> None:
        if self._fh is None or not packet:
            return
        t_us = int((time.time() if t_unix_s is None else t_unix_s) * 1e6)
        self._fh.write(struct.pack(">Q", t_us) + bytes(packet))
        self.records += 1

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
