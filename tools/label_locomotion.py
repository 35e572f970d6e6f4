#!/usr/bin/env python3
"""Add kinematic walk/run segments to an aha.motion_labels file.

Many CMU clips whose manifest category is not locomotion ("other", "sit-stand", "pick-reach") contain stretches of
plain walking or running (walking to a chair, across a room, in a playground). Labelled with the clip's category,
those stretches teach the model that "other" walks and leave "walk" with few starts and stops. This tool retargets
each such clip with `aha motion --from-bvh` and marks, as a segment:

- walk: the pelvis moves horizontally at 0.5-2.0 m/s (1 s moving average) for at least 1 s while it stays at
  standing height (above 0.75 m, bobbing less than 0.12 m) and both feet plant in turn (rules out crawling, jumping
  and hopping); the segment is widened on both sides while the pelvis still moves faster than 0.15 m/s at that
  height, so the start from standing and the stop belong to it;
- run: the same above 2.0 m/s for at least 1 s (bobbing up to 0.25 m).

Existing segments (the idle ones) are kept; new ones carry "source": "kinematic". Clips whose category already is
walk, run or turn are left as they are. Usage:

    tools/label_locomotion.py --aha target/release/aha --clips ../shared/data/mocap/cmu \
        --labels data/motion/cmu_labels.json [--out FILE]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

FPS = 30.0


def moving_average(x, n):
    if len(x) < n:
        return np.full_like(x, x.mean())
    k = np.ones(n) / n
    pad = n // 2
    return np.convolve(np.pad(x, (pad, n - 1 - pad), mode="edge"), k, mode="valid")


def spans(mask, min_len):
    out, t, n = [], 0, len(mask)
    while t < n:
        if mask[t]:
            s = t
            while t < n and mask[t]:
                t += 1
            if t - s >= min_len:
                out.append((s, t))
        else:
            t += 1
    return out


def both_feet_step(joints):
    """Each ankle (joints 7, 8) is planted (within 5 cm of its lowest height, slower than 0.3 m/s) on at least 15%
    of the frames: walking and running alternate feet, hopping does not."""
    for a in (7, 8):
        z = joints[:, a, 2]
        v = np.linalg.norm(np.gradient(joints[:, a, :2], axis=0), axis=1) * FPS
        if np.mean((z < z.min() + 0.05) & (v < 0.3)) < 0.15:
            return False
    return True


def locomotion_segments(joints):
    pelvis = joints[:, 0, :]
    n = len(pelvis)
    if n < 3:
        return []
    vel = np.gradient(pelvis[:, :2], axis=0) * FPS
    speed = moving_average(np.linalg.norm(vel, axis=1), int(FPS))
    height = pelvis[:, 2]
    found = []
    for label, lo, hi, min_s, bob in (("walk", 0.5, 2.0, 1.0, 0.12), ("run", 2.0, 8.0, 1.0, 0.25)):
        for s, e in spans((speed >= lo) & (speed < hi) & (height > 0.75), int(min_s * FPS)):
            if np.ptp(height[s:e]) > bob or not both_feet_step(joints[s:e]):
                continue
            if label == "walk":
                lo_z, hi_z = height[s:e].min() - 0.05, height[s:e].max() + 0.05
                while s > 0 and speed[s - 1] > 0.15 and lo_z < height[s - 1] < hi_z:
                    s -= 1
                while e < n and speed[e] > 0.15 and lo_z < height[e] < hi_z:
                    e += 1
            found.append((s, e, label))
    # Widened walk spans may reach into run spans: a run keeps its frames.
    found.sort()
    out = []
    for s, e, label in found:
        if out and s < out[-1][1]:
            ps, pe, pl = out[-1]
            if pl == "run" or label == "walk":
                s = pe
            else:
                out[-1] = (ps, s, pl)
        if e - s >= int(FPS):
            out.append((s, e, label))
    return [(round(s / FPS, 2), round(e / FPS, 2), label) for s, e, label in out]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--aha", default="target/release/aha")
    ap.add_argument("--clips", required=True)
    ap.add_argument("--labels", required=True)
    ap.add_argument("--out")
    args = ap.parse_args()
    with open(args.labels) as f:
        doc = json.load(f)
    added = {"walk": 0.0, "run": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        for clip in doc["clips"]:
            if clip["label"] in ("walk", "run", "turn"):
                continue
            clip["segments"] = [s for s in clip.get("segments", []) if s.get("source") != "kinematic"]
            npz = os.path.join(tmp, "m.npz")
            cmd = [args.aha, "motion", "--from-bvh", os.path.join(args.clips, clip["file"]), "--fps", str(clip["fps"]),
                   "--out-fps", str(FPS), "--out", npz]
            if clip.get("drop_first_frame"):
                cmd.append("--drop-first-frame")
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            joints = np.load(npz)["joints"]
            for s, e, label in locomotion_segments(joints):
                clip["segments"].append({"start_s": s, "end_s": e, "label": label, "source": "kinematic"})
                added[label] += e - s
                print(f"{clip['file']} ({clip['label']}: {clip['description']}): {label} {s:.2f}-{e:.2f} s")
            clip["segments"].sort(key=lambda x: x["start_s"])
    doc["note"] = doc["note"].split(" Kinematic walk/run")[0] + (
        " Kinematic walk/run segments (\"source\": \"kinematic\") inside clips of other categories come from"
        " tools/label_locomotion.py: pelvis at standing height moving 0.5-2.0 m/s (walk) or faster (run).")
    with open(args.out or args.labels, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    print(f"added walk {added['walk']:.1f} s, run {added['run']:.1f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
