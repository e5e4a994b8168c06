#!/usr/bin/env python3
"""splatbake `external:` inpainter using OpenCV's Telea fast-marching inpainting (non-generative).

Usage: inpaint_telea.py MANIFEST.json   (see docs/prepare.md, "External inpainter protocol")
The prompt and strength are read and ignored: Telea is deterministic. A diffusion inpainter
(SD-XL, MVInpainter) implements the same protocol and uses both.
"""
import json
import sys

import cv2


def main() -> int:
    if len(sys.argv) != 2:
        print("usage: inpaint_telea.py MANIFEST.json", file=sys.stderr)
        return 2
    with open(sys.argv[1]) as f:
        manifest = json.load(f)
    radius = 3
    for s in manifest["slices"]:
        image = cv2.imread(s["image"], cv2.IMREAD_COLOR)
        mask = cv2.imread(s["mask"], cv2.IMREAD_GRAYSCALE)
        if image is None or mask is None:
            print(f"cannot read {s['image']} or {s['mask']}", file=sys.stderr)
            return 1
        out = cv2.inpaint(image, mask, radius, cv2.INPAINT_TELEA)
        if not cv2.imwrite(s["output"], out):
            print(f"cannot write {s['output']}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
