#!/usr/bin/env python3
"""Writes OpenCV's predefined ArUco dictionaries to crates/collinear-detect/data/aruco_dicts.bin.

The dictionaries are data (bit patterns), read here from opencv-python
(cv2.aruco.getPredefinedDictionary(...).bytesList, rotation 0 of each marker) so that
collinear-detect can embed them with include_bytes!.

Format (all integers little-endian):
  b"CLNARUCO" u8 version(=1) u8 number_of_dictionaries
  per dictionary: u8 name_length, name (ASCII), u8 bits_per_side, u8 max_correction_bits,
                  u16 marker_count, marker_count x u64 code
A code holds the bits_per_side^2 data bits of the marker row-major from the top-left, the first
bit in the most significant used place (bit bits_per_side^2 - 1); a 1 bit is white.

Usage: python3 bench/tools/dump_aruco_dicts.py [OUTPUT]
"""
import os
import struct
import sys

import cv2

NAMES = [f"DICT_{n}X{n}_{c}" for n in (4, 5, 6, 7) for c in (50, 100, 250, 1000)]
NAMES.append("DICT_ARUCO_ORIGINAL")


def codes(dictionary):
    n = dictionary.markerSize
    out = []
    for marker in dictionary.bytesList:
        bits = cv2.aruco.Dictionary.getBitsFromByteList(marker.reshape(1, -1, 4), n)
        value = 0
        for b in bits.ravel():
            value = (value << 1) | int(b != 0)
        out.append(value)
    return n, out


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    default = os.path.join(here, "..", "..", "crates", "collinear-detect", "data", "aruco_dicts.bin")
    path = sys.argv[1] if len(sys.argv) > 1 else default
    blob = bytearray(b"CLNARUCO")
    blob += struct.pack("<BB", 1, len(NAMES))
    for name in NAMES:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        n, cs = codes(d)
        assert n * n <= 64, name
        blob += struct.pack("<B", len(name)) + name.encode("ascii")
        blob += struct.pack("<BBH", n, d.maxCorrectionBits, len(cs))
        blob += b"".join(struct.pack("<Q", c) for c in cs)
    with open(path, "wb") as f:
        f.write(blob)
    print(f"wrote {len(blob)} bytes, {len(NAMES)} dictionaries, to {path} (OpenCV {cv2.__version__})")


if __name__ == "__main__":
    main()
