"""Image augmentation of the student's training windows (the learner's side; RAD / DrQ style).

The env's visual randomisation draws one look per episode, so a student sees as many looks as it has
episodes. A held-out look at the corner of several ranges at once (the G1 rig's: dim warm light, dark
tables, a shifted camera) is then far from most of them. Augmenting every sampled window again widens
what the encoder sees at no rendering cost: a random shift of up to ``shift_px`` pixels (replicate
padding, then a crop; the camera's small offsets and rotations move the image by a few pixels) and a
colour jitter of strength ``colour`` (brightness ± 0.2·c, contrast and per-channel gains × (1 ± 0.2·c):
lighting level, contrast and colour casts). One draw per window, the same for all its frames, so the
history sees a consistent camera. The teacher's labels come from the privileged state and do not
change. The env's per-frame `g1_visual_dr.augment` (numpy, one draw per frame, no colour casts) has
already run on the stored frames; this one runs in torch on the sampled batch.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.nn import functional as F


def augment_frames(rgb: Tensor, shift_px: int, colour: float, generator: torch.Generator) -> Tensor:
    """uint8 windows [B, T, H, W, 3] → augmented uint8 windows of the same shape (one draw per window)."""
    if shift_px <= 0 and colour <= 0:
        return rgb
    b, t, h, w, _ = rgb.shape
    x = rgb.permute(0, 1, 4, 2, 3).reshape(b, t * 3, h, w).float()  # a window's frames share a draw
    if shift_px > 0:
        p = int(shift_px)
        padded = F.pad(x, (p, p, p, p), mode="replicate")
        dx, dy = torch.randint(0, 2 * p + 1, (2, b), generator=generator)
        x = torch.stack([padded[i, :, dy[i] : dy[i] + h, dx[i] : dx[i] + w] for i in range(b)])
    if colour > 0:
        x = x.reshape(b, t, 3, h, w) / 255.0

        def uniform(*shape: int) -> Tensor:
            return (torch.rand(*shape, generator=generator) * 2 - 1) * 0.2 * colour

        mean = x.mean(dim=(2, 3, 4), keepdim=True)
        x = (x - mean) * (1 + uniform(b, 1, 1, 1, 1)) + mean  # contrast about each frame's mean
        x = x * (1 + uniform(b, 1, 3, 1, 1)) + uniform(b, 1, 1, 1, 1)  # channel gains, brightness
        x = x.clamp(0.0, 1.0) * 255.0
    x = x.reshape(b, t, 3, h, w).permute(0, 1, 3, 4, 2)
    return x.round().to(torch.uint8)
