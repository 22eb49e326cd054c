#!/usr/bin/env python3
"""Cross-check of rvloss::png with Python's zlib (an independent inflate and CRC-32).

For each image (noise, few-colour noise, flat runs, gradients, stripes, a 1 x 1 and a wide
and a tall image) the C++ driver tests/tools/png_write.cpp encodes raw RGB bytes written here;
this script then parses the PNG chunks, checks every CRC with zlib.crc32, the IHDR fields and
the chunk order, inflates the concatenated IDAT data with zlib (which also checks the
Adler-32), undoes the row filters (PNG's five types, written here from the specification) and
requires the original bytes.
Exits 1 on the first mismatch.

  python3 tests/parity/png_zlib_check.py --tool build/tests/png_write
"""

import argparse
import os
import random
import struct
import subprocess
import sys
import tempfile
import zlib


def images():
    rng = random.Random(7)
    yield "1x1", 1, 1, bytes([10, 20, 30])
    yield "noise 64x48", 64, 48, bytes(rng.randrange(256) for _ in range(64 * 48 * 3))
    yield (
        "4-colour noise 300x200",
        300,
        200,
        bytes(rng.choice((0, 16, 128, 255)) for _ in range(300 * 200 * 3)),
    )
    yield "flat 500x400", 500, 400, bytes([16, 16, 16]) * (500 * 400)
    grad = bytearray()
    for y in range(256):
        for x in range(256):
            grad += bytes([x, y, (x * y) & 255])
    yield "gradient 256x256", 256, 256, bytes(grad)
    stripes = bytearray()
    for y in range(90):
        for x in range(700):
            stripes += bytes([255, 0, 0]) if (x // 7 + y // 5) % 3 == 0 else bytes([16, 16, 16])
    yield "stripes 700x90", 700, 90, bytes(stripes)
    yield "wide 20000x1", 20000, 1, bytes(rng.randrange(4) for _ in range(20000 * 3))
    yield "tall 1x5000", 1, 5000, bytes(rng.randrange(2) * 255 for _ in range(5000 * 3))


def decode(png):
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("bad signature")
    at, chunks = 8, []
    while at < len(png):
        (length,) = struct.unpack(">I", png[at : at + 4])
        kind, data = png[at + 4 : at + 8], png[at + 8 : at + 8 + length]
        (crc,) = struct.unpack(">I", png[at + 8 + length : at + 12 + length])
        if crc != zlib.crc32(kind + data):
            raise ValueError("CRC mismatch in %r" % kind)
        chunks.append((kind, data))
        at += 12 + length
    if at != len(png):
        raise ValueError("trailing bytes")
    kinds = [k for k, _ in chunks]
    if kinds[0] != b"IHDR" or kinds[-1] != b"IEND" or set(kinds[1:-1]) != {b"IDAT"}:
        raise ValueError("chunk order %r" % kinds)
    w, h, depth, colour, comp, filt, lace = struct.unpack(">IIBBBBB", chunks[0][1])
    if (depth, colour, comp, filt, lace) != (8, 2, 0, 0, 0):
        raise ValueError("IHDR fields %r" % ((depth, colour, comp, filt, lace),))
    d = zlib.decompressobj()
    raw = d.decompress(b"".join(data for k, data in chunks if k == b"IDAT")) + d.flush()
    if not d.eof or d.unused_data:
        raise ValueError("zlib stream not terminated exactly")
    row = 3 * w
    if len(raw) != (row + 1) * h:
        raise ValueError("inflated %d bytes, expected %d" % (len(raw), (row + 1) * h))
    out, prev = bytearray(), bytearray(row)
    for y in range(h):
        kind, cur = raw[y * (row + 1)], bytearray(raw[y * (row + 1) + 1 : (y + 1) * (row + 1)])
        if kind > 4:
            raise ValueError("row %d uses filter %d" % (y, kind))
        for x in range(row):
            a = cur[x - 3] if x >= 3 else 0
            b, c = prev[x], prev[x - 3] if x >= 3 else 0
            if kind == 1:
                cur[x] = (cur[x] + a) & 255
            elif kind == 2:
                cur[x] = (cur[x] + b) & 255
            elif kind == 3:
                cur[x] = (cur[x] + (a + b) // 2) & 255
            elif kind == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else b if pb <= pc else c
                cur[x] = (cur[x] + pred) & 255
        out += cur
        prev = cur
    return w, h, bytes(out), kinds.count(b"IDAT")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tool", required=True)
    args = ap.parse_args()
    failed = 0
    with tempfile.TemporaryDirectory() as tmp:
        raw_path, png_path = os.path.join(tmp, "in.rgb"), os.path.join(tmp, "out.png")
        for name, w, h, rgb in images():
            with open(raw_path, "wb") as f:
                f.write(rgb)
            subprocess.run([args.tool, str(w), str(h), raw_path, png_path], check=True)
            with open(png_path, "rb") as f:
                png = f.read()
            try:
                dw, dh, got, n_idat = decode(png)
                ok = (dw, dh, got) == (w, h, rgb)
                why = "" if ok else "pixels or size differ"
            except ValueError as e:
                ok, why, n_idat = False, str(e), 0
            print(
                "%-4s %-24s %8d -> %8d bytes, %d IDAT %s"
                % ("ok" if ok else "FAIL", name, len(rgb), len(png), n_idat, why)
            )
            failed += not ok
    print("png_zlib_check: %s" % ("FAILED" if failed else "all images decode exactly"))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
