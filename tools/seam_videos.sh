#!/usr/bin/env bash
# Orbit videos of a walk and a sit-stand rollout of the default model, with the seam blend (the default) and without
# it (--no-seam-blend), to compare the seams by eye (issue 17). Usage: tools/seam_videos.sh OUT [SIZE] [SECONDS]
# Writes OUT/{walk,sit-stand}-{blend,raw}.{mp4|apng} (an animated PNG where ffmpeg is missing) and the motions.
set -euo pipefail
out=${1:?usage: tools/seam_videos.sh OUT [SIZE] [SECONDS]}
size=${2:-480x270}
seconds=${3:-6}
aha=${AHA:-aha}
mkdir -p "$out"
# The floor and avatar of the demo (a checkerboard of Gaussians under the walk, the default avatar).
"$aha" demo --out "$out/demo" --size 64x36 --seconds 1 >/dev/null 2>&1
if command -v ffmpeg >/dev/null 2>&1; then ext=mp4; else ext=apng; fi
for label in walk sit-stand; do
    for mode in blend raw; do
        extra=()
        [ "$mode" = raw ] && extra=(--no-seam-blend)
        name="$label-$mode"
        "$aha" motion --label "$label" --seconds "$seconds" --seed 11 "${extra[@]}" --out "$out/$name.npz"
        # Orbit the middle of the motion (numpy reads motion.npz).
        target=$(python3 -c "import numpy as n,sys; j=n.load(sys.argv[1])['joints'][:,0]; c=(j.min(0)+j.max(0))/2; print(f'{c[0]:.3f},{c[1]:.3f},0.9')" "$out/$name.npz")
        "$aha" pose --avatar "$out/demo/avatar.bin" --motion "$out/$name.npz" --out "$out/$name.bin"
        "$aha" render --scene "$out/demo/floor.ply" --track "$out/$name.bin" --camera orbit --up z \
            --target="$target" --radius 5 --elevation 15 --turns 0.5 --size "$size" \
            --background 0.85,0.9,0.97 --out "$out/$name" --video "$out/$name.$ext"
        rm -f "$out/$name.bin"  # the posed track (hundreds of MB); the motion and frames stay
    done
done
echo "wrote $out/{walk,sit-stand}-{blend,raw}.$ext"
