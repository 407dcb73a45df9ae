"""A small XDF writer for the tests (pyxdf reads XDF but has no writer).

Writes the chunk format of the XDF specification (https://github.com/sccn/xdf/wiki/Specifications):
the magic ``XDF:``, then chunks ``[NumLengthBytes][Length][Tag uint16][Content]``: a FileHeader (tag 1),
each stream's StreamHeader (tag 2, XML), its Samples (tag 3: numeric float32 or string values, each
sample with its 8-byte timestamp) and its StreamFooter (tag 6), as LabRecorder lays them out.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np


@dataclass
class XdfStream:
    """One stream: numeric samples (n x channels) or strings (a list of one-value samples), timestamps (s)."""

    name: str
    type: str
    nominal_srate: float
    channel_labels: list
    time_stamps: np.ndarray
    samples: object
    unit: str = "microvolts"
    channel_format: str = "float32"
    extra: dict = field(default_factory=dict)


def _varlen(n: int) -> bytes:
    if n < 256:
        return struct.pack("<BB", 1, n)
    if n < 2 ** 32:
        return struct.pack("<BI", 4, n)
    return struct.pack("<BQ", 8, n)


def _chunk(tag: int, content: bytes) -> bytes:
    return _varlen(len(content) + 2) + struct.pack("<H", tag) + content


def _header_xml(s: XdfStream) -> bytes:
    chans = "".join(f"<channel><label>{escape(c)}</label><unit>{escape(s.unit)}</unit><type>{escape(s.type)}</type>"
                    f"</channel>" for c in s.channel_labels)
    return (f'<?xml version="1.0"?><info><name>{escape(s.name)}</name><type>{escape(s.type)}</type>'
            f"<channel_count>{len(s.channel_labels)}</channel_count><nominal_srate>{s.nominal_srate:g}"
            f"</nominal_srate><channel_format>{s.channel_format}</channel_format><created_at>0</created_at>"
            f"<desc><channels>{chans}</channels></desc></info>").encode()


def _samples(s: XdfStream, lo: int, hi: int) -> bytes:
    out = [_varlen(hi - lo)]
    for k in range(lo, hi):
        out.append(struct.pack("<Bd", 8, float(s.time_stamps[k])))
        if s.channel_format == "string":
            for value in s.samples[k]:
                b = str(value).encode()
                out.append(_varlen(len(b)) + b)
        else:
            out.append(np.asarray(s.samples[k], "<f4").tobytes())
    return b"".join(out)


def write_xdf(path, streams: list[XdfStream], chunk_samples: int = 500) -> Path:
    """Write ``streams`` to ``path`` as an XDF file; returns the path."""
    path = Path(path)
    parts = [b"XDF:", _chunk(1, b'<?xml version="1.0"?><info><version>1.0</version></info>')]
    for sid, s in enumerate(streams, start=1):
        parts.append(_chunk(2, struct.pack("<I", sid) + _header_xml(s)))
    for sid, s in enumerate(streams, start=1):
        n = len(s.time_stamps)
        for lo in range(0, n, chunk_samples):
            parts.append(_chunk(3, struct.pack("<I", sid) + _samples(s, lo, min(n, lo + chunk_samples))))
    for sid, s in enumerate(streams, start=1):
        t = s.time_stamps
        footer = (f'<?xml version="1.0"?><info><first_timestamp>{t[0] if len(t) else 0}</first_timestamp>'
                  f"<last_timestamp>{t[-1] if len(t) else 0}</last_timestamp><sample_count>{len(t)}</sample_count>"
                  f"<measured_srate>{s.nominal_srate:g}</measured_srate></info>").encode()
        parts.append(_chunk(6, struct.pack("<I", sid) + footer))
    path.write_bytes(b"".join(parts))
    return path
