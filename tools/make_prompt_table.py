#!/usr/bin/env python3
"""Make a prompt table for DART models: text prompt -> 512-D CLIP embedding, as DART computes it.

DART (utils/misc_util.py, dataset.py) encodes text with OpenAI CLIP ViT-B/32's `encode_text` (weights converted to
fp16 on GPU), takes the raw 512-D projection of the end-of-text token (NOT L2-normalised) and uses zeros for the empty
prompt. Multi-action prompts "a and b" are sorted and re-joined ("compose_texts_with_and").

Needs `pip install torch git+https://github.com/openai/CLIP` (not an aha dependency). Run once:

    python tools/make_prompt_table.py walk "turn left" "sit on chair" > prompts.json

and pass the file to `aha motion --prompts prompts.json`. The output is JSON:
{"format": "aha.prompts", "format_version": 1, "encoder": "...", "dim": 512, "prompts": {"walk": [...], ...}}
"""
import json
import sys


def compose(text):
    parts = [p.strip() for p in text.split(" and ")]
    return " and ".join(sorted(parts)) if len(parts) > 1 else text


def main():
    prompts = sys.argv[1:]
    if not prompts:
        sys.exit(__doc__)
    import clip
    import torch

    device = "cuda" if torch.cuda.is_available() else "cpu"
    model, _ = clip.load("ViT-B/32", device=device, jit=False)
    if device == "cuda":
        clip.model.convert_weights(model)  # fp16, as DART runs it
    model.eval()
    out = {}
    with torch.no_grad():
        for p in prompts:
            if p == "":
                out[p] = [0.0] * 512
                continue
            tokens = clip.tokenize([compose(p)], truncate=True).to(device)
            out[p] = model.encode_text(tokens).float()[0].cpu().tolist()
    json.dump(
        {
            "format": "aha.prompts",
            "format_version": 1,
            "encoder": "openai-clip ViT-B/32 encode_text, not normalised" + (" (fp16)" if device == "cuda" else " (fp32)"),
            "dim": 512,
            "prompts": out,
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main()
