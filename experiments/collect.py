#!/usr/bin/env python3
"""Collect the experiments' metrics (aha eval's metrics-on.json / metrics-off.json per run) into results.csv and
results.md, and the runs' rendered frames into contact_sheet.png. Standard library only.

    python3 collect.py --out OUT RUN [RUN ...]      # RUN = ROOM-SEED-CONTROLLER, a folder under OUT
"""
import argparse
import csv
import json
import struct
import sys
import zlib
from pathlib import Path

COLUMNS = [
    "run", "room", "seed", "controller", "refine",
    "walk_success", "sit_success", "stand_success", "reach_success",
    "deepest_m", "collision_frame_share", "walk_skating_ratio", "jerk_m_s3",
    "penetration_share", "contact_distance_median_m", "sliding_speed_mean_m_s",
]


def row(run, refine, m):
    s = m["scene_motion"]
    t = m.get("track", {})
    room, seed, controller = run.rsplit("-", 2)
    r = {"run": run, "room": room, "seed": seed, "controller": controller, "refine": refine}
    for verb in ["walk", "sit", "stand", "reach"]:
        v = s["per_verb"].get(verb)
        r[f"{verb}_success"] = f"{v['success']}/{v['judged']}" if v else ""
    for k in ["deepest_m", "collision_frame_share", "walk_skating_ratio", "jerk_m_s3"]:
        r[k] = f"{s[k]:.4f}"
    for k in ["penetration_share", "contact_distance_median_m", "sliding_speed_mean_m_s"]:
        r[k] = f"{t[k]:.4f}" if k in t else ""
    return r


def read_png(path):
    """8-bit RGB or RGBA, non-interlaced PNG -> (width, height, rows of RGB bytes)."""
    data = path.read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG")
    pos, idat, w = 8, b"", 0
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or colour not in (2, 6) or interlace:
                raise ValueError(f"{path}: only 8-bit RGB/RGBA non-interlaced PNGs")
            bpp = 3 if colour == 2 else 4
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = zlib.decompress(idat)
    stride = w * bpp
    rows, prev = [], bytearray(stride)
    for y in range(h):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b, c = prev[i], prev[i - bpp] if i >= bpp else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        prev = line
        rows.append(bytes(line) if bpp == 3 else bytes(v for k, v in enumerate(line) if k % 4 != 3))
    return w, h, rows


def write_png(path, w, h, rows):
    raw = b"".join(b"\x00" + r for r in rows)
    chunk = lambda k, b: struct.pack(">I", len(b)) + k + b + struct.pack(">I", zlib.crc32(k + b) & 0xFFFFFFFF)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    path.write_bytes(png)


def contact_sheet(frames, path, columns=4):
    images = [read_png(f) for f in frames]
    if not images:
        return
    w, h = images[0][0], images[0][1]
    n_rows = (len(images) + columns - 1) // columns
    sheet = [bytearray(b"\xff" * (w * columns * 3)) for _ in range(h * n_rows)]
    for k, (iw, ih, rows) in enumerate(images):
        if (iw, ih) != (w, h):
            raise ValueError(f"{frames[k]}: {iw}x{ih}, the others are {w}x{h}")
        x0, y0 = (k % columns) * w * 3, (k // columns) * h
        for y, r in enumerate(rows):
            sheet[y0 + y][x0:x0 + w * 3] = r
    write_png(path, w * columns, h * n_rows, [bytes(r) for r in sheet])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("runs", nargs="+")
    a = ap.parse_args()
    rows = []
    for run in a.runs:
        if run.count("-") < 2:
            sys.exit(f"collect.py: {run}: a run is ROOM-SEED-CONTROLLER")
        for refine in ["off", "on"]:
            p = a.out / run / f"metrics-{refine}.json"
            try:
                rows.append(row(run, refine, json.loads(p.read_text())))
            except (OSError, KeyError, ValueError) as e:
                sys.exit(f"collect.py: {p}: {e}")
    with open(a.out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    md = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    md += ["| " + " | ".join(r[c] for c in COLUMNS) + " |" for r in rows]
    (a.out / "results.md").write_text("\n".join(md) + "\n")
    frames = [a.out / run / "frame.png" for run in a.runs if (a.out / run / "frame.png").exists()]
    contact_sheet(frames, a.out / "contact_sheet.png")
    print(f"collect.py: {len(rows)} rows -> {a.out / 'results.csv'}, {a.out / 'results.md'}; "
          f"{len(frames)} frames -> {a.out / 'contact_sheet.png'}")


if __name__ == "__main__":
    main()
