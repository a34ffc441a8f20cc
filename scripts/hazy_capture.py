"""A hard capture for ``autoint process-data``: an LLFF scene's photos with their contrast
reduced (a hazy or dim capture), on which COLMAP's default SIFT settings find too few features
to build any model.

    .venv/bin/python scripts/hazy_capture.py PATH/TO/nerf_llff_data/fern /tmp/hazy_fern
    .venv/bin/autoint process-data /tmp/hazy_fern /tmp/hazy_fern_scene --threads 2
    .venv/bin/python scripts/check_poses.py /tmp/hazy_fern_scene PATH/TO/nerf_llff_data/fern

Each pixel becomes 0.5 + contrast · (value − 0.5) (default contrast 0.1), rounded to 8 bits.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from PIL import Image


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", type=Path, help="an LLFF scene folder (its images_8/ is used)")
    ap.add_argument("out", type=Path, help="new folder for the hazy images")
    ap.add_argument("--contrast", type=float, default=0.1)
    ap.add_argument("--images", default="images_8", help="which image folder of the scene")
    args = ap.parse_args(argv)
    files = sorted((args.scene / args.images).glob("*.png"))
    if not files:
        sys.exit(f"hazy_capture: no PNGs in {args.scene / args.images}")
    args.out.mkdir(parents=True, exist_ok=False)
    for path in files:
        img = np.asarray(Image.open(path).convert("RGB"), np.float32) / 255
        hazy = 0.5 + args.contrast * (img - 0.5)
        Image.fromarray(np.round(hazy * 255).clip(0, 255).astype(np.uint8)).save(
            args.out / path.name
        )
    print(f"{len(files)} images in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
