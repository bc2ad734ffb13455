#!/usr/bin/env bash
# Seeds of the video-frame fuzzer (fuzz_video.cpp) in tests/fuzz/corpus/fuzz_video/: frame 0 of
# synthetic recordings of tests/fuzz/video_experiment.toml (silotwin render: 80x200, noise 3 levels)
# as PNG 8-bit, PNG 16-bit and TIFF 16-bit files (mode byte 0: encoded; 2: scale inferred), and the
# same frames as raw 8- and 16-bit images (mode bytes 1 and 3; shift 3 rows). Run once; libFuzzer's
# merged corpus grows from them.
#   tests/fuzz/make_video_seeds.sh build-integ/bin/silotwin
set -euo pipefail
cd "$(dirname "$0")/../.."
silotwin=${1:-build/bin/silotwin}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
out=tests/fuzz/corpus/fuzz_video
mkdir -p "$out"
printf 't_s,h_mm\n0,12\n0.2,11\n0.4,9.5\n' > "$scratch/h.csv"
for codec in png png16 tiff16; do
  "$silotwin" -q render -e tests/fuzz/video_experiment.toml -t "$scratch/h.csv" --codec "$codec" \
    --size 80x200 --noise 3 --lead-in-s 0.08 --tail-s 0 -o "$scratch/$codec" --truth "$scratch/$codec.csv"
  frame=$(ls "$scratch/$codec" | head -1)
  for mode in 0 2; do
    { printf "\\x0$mode"; cat "$scratch/$codec/$frame"; } > "$out/seed_${codec}_mode$mode"
  done
  [ "$codec" = tiff16 ] && continue
  /usr/bin/python3 - "$scratch/$codec/$frame" "$out/seed_${codec}_raw" <<'PY'
import struct, sys
import numpy as np
from PIL import Image
a = np.array(Image.open(sys.argv[1]))
wide = a.dtype != np.uint8
h, w = a.shape
header = struct.pack("<HHB", w - 1, h - 1, (3 << 1) | int(wide))
pixels = a.astype("<u2").tobytes() if wide else a.astype(np.uint8).tobytes()
for mode in (1, 3):
    with open(f"{sys.argv[2]}_mode{mode}", "wb") as f:
        f.write(bytes([mode]) + header + pixels)
PY
done
ls -la "$out"
