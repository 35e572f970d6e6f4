#!/usr/bin/env bash
# Render the default avatar performing every label of a motion model, with an orbit camera, one MP4 per label.
# Usage: tools/render_labels.sh [MODEL_DIR] [OUT_DIR] [SECONDS] [SIZE]
#   MODEL_DIR defaults to the embedded default model (pass "" for it), OUT_DIR to label_videos, SECONDS to 6,
#   SIZE to 640x480. Needs `aha` on PATH (or AHA=path/to/aha) and ffmpeg for the MP4s.
set -euo pipefail
model=${1:-}
out=${2:-label_videos}
seconds=${3:-6}
size=${4:-640x480}
aha=${AHA:-aha}
mkdir -p "$out"
model_args=()
[ -n "$model" ] && model_args=(--model "$model")
labels_file=${model:+$model/labels.json}
if [ -z "$labels_file" ]; then
    labels="walk run turn sit-stand pick-reach idle other"
else
    labels=$(python3 -c "import json,sys; print(' '.join(json.load(open(sys.argv[1]))['prompts']))" "$labels_file")
fi
"$aha" avatar --default --out "$out/avatar.bin"
"$aha" demo --out "$out/floor_demo" --size 64x36 --seconds 1 >/dev/null 2>&1 || true
for label in $labels; do
    "$aha" motion "${model_args[@]}" --label "$label" --seconds "$seconds" --seed 0 --out "$out/$label.npz"
    "$aha" pose --avatar "$out/avatar.bin" --motion "$out/$label.npz" --out "$out/$label.bin"
    # Orbit around the middle of the path, far enough to keep all of it in view.
    read -r target radius < <(python3 -c "
import numpy as np, sys
t = np.load(sys.argv[1])['trans']
mid = (t.min(0) + t.max(0)) / 2
print(f'{mid[0]:.3f},{mid[1]:.3f},0.9', max(4.0, float(np.ptp(t[:, :2], 0).max()) / 2 + 3.0))" "$out/$label.npz")
    "$aha" render --scene "$out/floor_demo/floor.ply" --track "$out/$label.bin" --camera orbit --up z --turns 0.5 \
        --target="$target" --radius "$radius" --elevation 15 --size "$size" --background 0.85,0.9,0.97 \
        --out "$out/$label" --video "$out/$label.mp4"
done
echo "videos in $out/*.mp4"
