"""Frames of a video side by side in one PNG (the image strips in the docs and the README).

dexdribbler play --policy pretrained:go1_dexdribbler --dribble-and-stop --seconds 8 --video d.mp4
python scripts/image_strip.py d.mp4 strip.png --every-s 1.0 --max-frames 8
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("video")
    parser.add_argument("out")
    parser.add_argument("--every-s", type=float, default=1.0, help="seconds between frames")
    parser.add_argument("--max-frames", type=int, default=8)
    parser.add_argument("--scale", type=float, default=0.5, help="size of each frame relative to the video's")
    args = parser.parse_args()
    if args.every_s <= 0 or args.max_frames < 1 or not 0 < args.scale <= 1:
        sys.exit(f"image_strip: need --every-s > 0, --max-frames >= 1, 0 < --scale <= 1; got {vars(args)}")
    import imageio.v2 as imageio

    from dexdribbler.utils.atomic import atomic_path

    try:
        reader = imageio.get_reader(args.video, format="FFMPEG")
    except (OSError, ValueError) as err:
        sys.exit(f"image_strip: cannot read {args.video!r} as a video ({err})")
    fps = reader.get_meta_data().get("fps", 50.0)
    step = max(1, round(args.every_s * fps))
    frames = [frame for i, frame in enumerate(reader) if i % step == 0][: args.max_frames]
    if not frames:
        sys.exit(f"image_strip: {args.video!r} has no frames")
    stride = max(1, round(1 / args.scale))
    tiles = [f[::stride, ::stride] for f in frames]
    gap = np.full((tiles[0].shape[0], 4, 3), 255, dtype=np.uint8)
    strip = np.concatenate([x for t in tiles for x in (t, gap)][:-1], axis=1)
    with atomic_path(args.out) as tmp:
        imageio.imwrite(tmp, strip)
    print(f"{len(frames)} frames, every {step / fps:.2f} s, written to {args.out}")


if __name__ == "__main__":
    main()
