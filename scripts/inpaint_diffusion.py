#!/usr/bin/env python3
"""Reference splatbake `external:` inpainter for the paper's diffusion route (SD-XL inpainting).

Usage: inpaint_diffusion.py MANIFEST.json   (see docs/prepare.md, "The diffusion route")

    splatbake convert melon.glb -o melon.ply --fill \
        --texture "external:python scripts/inpaint_diffusion.py" \
        --prompt "a slice of watermelon" --texture-resolution 256

Needs torch, diffusers, transformers and accelerate (not in splatbake's test requirements) and,
in practice, a GPU. Environment:
  SPLATBAKE_INPAINT_MODEL  diffusers model id or local path
                           (default diffusers/stable-diffusion-xl-1.0-inpainting-0.1)
  SPLATBAKE_INPAINT_STEPS  denoising steps (default 30)
  SPLATBAKE_INPAINT_SEED   base seed; slice k uses seed + k (default 0)

Each slice is scaled up so that its longer side is 1024 px (the model's native size, both sides
a multiple of 8), inpainted with the manifest's prompt and strength (1.0 for splatbake's coarse
pass, 0.1 for refinement, as in the paper), scaled back, and composited so that only the masked
pixels change. The prompt form of the paper is "a slice of [object]".
"""
import json
import os
import sys

NATIVE = 1024


def scaled_size(width, height):
    s = NATIVE / max(width, height)
    return max(8, round(width * s / 8) * 8), max(8, round(height * s / 8) * 8)


def main() -> int:
    if len(sys.argv) != 2:
        print("usage: inpaint_diffusion.py MANIFEST.json", file=sys.stderr)
        return 2
    with open(sys.argv[1]) as f:
        manifest = json.load(f)
    import numpy as np
    import torch
    from diffusers import AutoPipelineForInpainting
    from PIL import Image

    model = os.environ.get("SPLATBAKE_INPAINT_MODEL", "diffusers/stable-diffusion-xl-1.0-inpainting-0.1")
    steps = int(os.environ.get("SPLATBAKE_INPAINT_STEPS", "30"))
    seed = int(os.environ.get("SPLATBAKE_INPAINT_SEED", "0"))
    device = "cuda" if torch.cuda.is_available() else "cpu"
    dtype = torch.float16 if device == "cuda" else torch.float32
    pipe = AutoPipelineForInpainting.from_pretrained(model, torch_dtype=dtype).to(device)
    pipe.set_progress_bar_config(disable=True)
    prompt = manifest.get("prompt") or "a slice of an object"
    # diffusers rejects strength 0; splatbake sends 1.0 and 0.1.
    strength = min(1.0, max(0.01, float(manifest.get("strength", 1.0))))
    for k, s in enumerate(manifest["slices"]):
        image = Image.open(s["image"]).convert("RGB")
        mask = Image.open(s["mask"]).convert("L")
        size = scaled_size(*image.size)
        generator = torch.Generator(device=device).manual_seed(seed + k)
        out = pipe(
            prompt=prompt,
            image=image.resize(size, Image.BICUBIC),
            mask_image=mask.resize(size, Image.NEAREST),
            width=size[0],
            height=size[1],
            strength=strength,
            num_inference_steps=steps,
            generator=generator,
        ).images[0]
        out = out.resize(image.size, Image.LANCZOS)
        keep = np.asarray(mask)[..., None] < 128
        merged = np.where(keep, np.asarray(image), np.asarray(out.convert("RGB")))
        Image.fromarray(merged.astype(np.uint8)).save(s["output"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
