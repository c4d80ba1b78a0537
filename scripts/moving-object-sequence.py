#!/usr/bin/env python3
"""Writes a frod `sequence` source: a textured disk (about 5 % of the field) moving 25 px a frame
over scenes/occlusion's back plane, 16 frames (frame_NN.json, front_NN.png, back.png).

Usage: scripts/moving-object-sequence.py OUT_DIR
Then: froctl stream start --source sequence --sequence-dir OUT_DIR (docs/DAEMON.md measured it).
Plain Python (zlib) so that it needs nothing the set-up script does not install."""
import math
import shutil
import struct
import sys
import zlib
from pathlib import Path


def write_png_rgba(path, width, height, rows):
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    raw = b"".join(b"\x00" + r for r in rows)
    header = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: moving-object-sequence.py OUT_DIR")
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(Path(__file__).resolve().parent.parent / "scenes" / "occlusion" / "back.png", out / "back.png")
    width, height, radius = 700, 350, 45
    for k in range(16):
        cx, cy = 150 + 25 * k, 175
        rows = []
        for y in range(height):
            row = bytearray(width * 4)
            for x in range(max(0, cx - radius - 1), min(width, cx + radius + 2)):
                if math.hypot(x - cx, y - cy) <= radius:
                    v = int(128 + 100 * math.sin(x * 0.3) * math.cos(y * 0.3))
                    row[4 * x:4 * x + 4] = bytes((v, 255 - v, 180, 255))
            rows.append(bytes(row))
        write_png_rgba(out / f"front_{k:02d}.png", width, height, rows)
        (out / f"frame_{k:02d}.json").write_text(
            '{"planes":[{"image":"back.png","depth_d":0.5},{"image":"front_%02d.png","depth_d":1.5}]}\n' % k)


if __name__ == "__main__":
    main()
