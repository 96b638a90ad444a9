"""A small EXIF reader: the tags a capture import needs, from a JPEG's APP1 segment (no Pillow).

JPEG: SOI, then segments ``FF xx`` with a 2-byte big-endian length; EXIF is an APP1 (``FF E1``)
segment starting ``Exif\\0\\0``, holding a TIFF structure: byte order (``II`` little, ``MM`` big),
42, the offset of IFD0; an IFD is a 2-byte count of 12-byte entries (tag, type, count, value or
offset to it when longer than 4 bytes) and the offset of the next IFD. IFD0 points to the Exif
sub-IFD with tag 0x8769 (TIFF 6.0; CIPA DC-008 / Exif 2.3 for the tag numbers).
"""

from __future__ import annotations

import datetime as _dt
import os
import struct
from pathlib import Path

# tag number -> name, for the tags read here (IFD0 and the Exif sub-IFD)
TAGS = {
    0x010F: "Make",
    0x0110: "Model",
    0x0112: "Orientation",
    0x0132: "DateTime",
    0x8769: "ExifIFDPointer",
    0x829A: "ExposureTime",
    0x829D: "FNumber",
    0x8827: "ISOSpeedRatings",
    0x9003: "DateTimeOriginal",
    0x9011: "OffsetTimeOriginal",
    0x9291: "SubSecTimeOriginal",
    0x920A: "FocalLength",
    0xA002: "PixelXDimension",
    0xA003: "PixelYDimension",
    0xA20E: "FocalPlaneXResolution",
    0xA20F: "FocalPlaneYResolution",
    0xA210: "FocalPlaneResolutionUnit",
    0xA405: "FocalLengthIn35mmFilm",
}
_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8}


class ExifError(ValueError):
    """The file is not a JPEG, or its EXIF block is malformed; the message names the file."""


def _jpeg_app1(data: bytes, name: str) -> bytes | None:
    if data[:2] != b"\xff\xd8":
        raise ExifError(f"{name}: not a JPEG file (no SOI marker)")
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise ExifError(f"{name}: corrupt JPEG segment at byte {i}")
        marker = data[i + 1]
        if marker in (0xD9, 0xDA):  # EOI, start of scan: no metadata after this
            return None
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        body = data[i + 4 : i + 2 + length]
        if marker == 0xE1 and body[:6] == b"Exif\x00\x00":
            return body[6:]
        i += 2 + length
    return None


def _value(tiff: bytes, e: str, typ: int, count: int, raw: bytes, name: str):
    size = _SIZES.get(typ)
    if size is None:
        return None
    n = size * count
    if n > 4:
        (off,) = struct.unpack(e + "I", raw)
        if off + n > len(tiff):
            raise ExifError(f"{name}: EXIF value at offset {off} runs past the block")
        raw = tiff[off : off + n]
    else:
        raw = raw[:n]
    if typ == 2:  # ASCII, NUL-terminated
        return raw.split(b"\x00", 1)[0].decode("latin-1").strip()
    if typ in (1, 7):
        return raw if typ == 7 else list(raw)
    fmt = {3: "H", 4: "I", 5: "II", 6: "b", 8: "h", 9: "i", 10: "ii", 11: "f", 12: "d"}[typ]
    vals = list(struct.unpack(e + fmt * count, raw))
    if typ in (5, 10):
        vals = [a / b if b else float("nan") for a, b in zip(vals[0::2], vals[1::2], strict=True)]
    return vals[0] if count == 1 else vals


def _ifd(tiff: bytes, e: str, off: int, name: str) -> dict:
    if off + 2 > len(tiff):
        raise ExifError(f"{name}: EXIF IFD offset {off} is outside the block")
    (n,) = struct.unpack(e + "H", tiff[off : off + 2])
    out = {}
    for k in range(n):
        p = off + 2 + 12 * k
        if p + 12 > len(tiff):
            raise ExifError(f"{name}: EXIF IFD entry {k} is truncated")
        tag, typ, count = struct.unpack(e + "HHI", tiff[p : p + 8])
        if tag in TAGS:
            out[TAGS[tag]] = _value(tiff, e, typ, count, tiff[p + 8 : p + 12], name)
    return out


def read_exif(path: str | os.PathLike) -> dict:
    """The tags of :data:`TAGS` present in a JPEG (by name; rationals as floats). {} without EXIF."""
    name = str(path)
    data = Path(path).read_bytes()
    tiff = _jpeg_app1(data, name)
    if tiff is None:
        return {}
    if tiff[:4] not in (b"II*\x00", b"MM\x00*"):
        raise ExifError(f"{name}: EXIF block without a TIFF header")
    e = "<" if tiff[:2] == b"II" else ">"
    (ifd0,) = struct.unpack(e + "I", tiff[4:8])
    tags = _ifd(tiff, e, ifd0, name)
    sub = tags.pop("ExifIFDPointer", None)
    if sub is not None:
        tags.update(_ifd(tiff, e, int(sub), name))
    return tags


def capture_time(tags: dict) -> tuple[float | None, bool]:
    """(seconds, is_utc) of DateTimeOriginal (+ SubSecTimeOriginal, OffsetTimeOriginal).

    With an offset the time is a UTC Unix time; without, it is local wall-clock time expressed
    as if it were UTC (good for differences between photos, not for an absolute clock)."""
    text = tags.get("DateTimeOriginal") or tags.get("DateTime")
    if not text:
        return None, False
    try:
        t = _dt.datetime.strptime(text.strip(), "%Y:%m:%d %H:%M:%S")
    except ValueError:
        return None, False
    sub = str(tags.get("SubSecTimeOriginal") or "").strip()
    frac = float("0." + sub) if sub.isdigit() else 0.0
    off = str(tags.get("OffsetTimeOriginal") or "").strip()
    seconds = t.replace(tzinfo=_dt.UTC).timestamp() + frac
    if len(off) == 6 and off[0] in "+-" and off[3] == ":":
        sign = 1 if off[0] == "+" else -1
        seconds -= sign * (int(off[1:3]) * 3600 + int(off[4:6]) * 60)
        return seconds, True
    return seconds, False


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of an image as stored: a JPEG's SOF segment or a PNG's IHDR, without
    decoding it; other formats through OpenCV."""
    p = Path(path)
    with p.open("rb") as f:
        head = f.read(1 << 16)
        if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24:
            w, h = struct.unpack(">II", head[16:24])
            return int(w), int(h)
        if head[:2] == b"\xff\xd8":
            data = head + f.read()
            i = 2
            while i + 9 < len(data):
                if data[i] != 0xFF:
                    break
                marker = data[i + 1]
                if 0xD0 <= marker <= 0xD9 or marker == 0x01:
                    i += 2
                    continue
                (length,) = struct.unpack(">H", data[i + 2 : i + 4])
                if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                    h, w = struct.unpack(">HH", data[i + 5 : i + 9])
                    return int(w), int(h)
                i += 2 + length
            raise ExifError(f"{p}: JPEG without a frame header (SOF)")
    import cv2

    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ExifError(f"{p}: OpenCV cannot read this image")
    return int(img.shape[1]), int(img.shape[0])
