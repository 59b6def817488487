"""The learner's window augmentation: one draw per window, shifts within bounds, colours in range."""

import numpy as np
import pytest
import torch

from dexray.learners.image_augment import augment_frames


def windows(b=8, t=3, size=16, seed=0):
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 256, (b, 1, size, size, 3), dtype=np.uint8)
    return torch.as_tensor(np.repeat(frame, t, axis=1))  # every window holds one frame T times


def test_off_is_the_identity_and_the_output_keeps_shape_and_dtype():
    x = windows()
    g = torch.Generator().manual_seed(0)
    assert augment_frames(x, 0, 0.0, g) is x
    y = augment_frames(x, 2, 1.0, g)
    assert y.shape == x.shape and y.dtype == torch.uint8


@pytest.mark.parametrize("shift, colour", [(3, 0.0), (0, 1.0), (3, 1.0)])
def test_every_frame_of_a_window_gets_the_same_draw_and_windows_get_different_ones(shift, colour):
    y = augment_frames(windows(), shift, colour, torch.Generator().manual_seed(1))
    assert torch.equal(y[:, 0], y[:, 1]) and torch.equal(y[:, 0], y[:, 2])
    per_window = [
        augment_frames(windows(b=1), shift, colour, torch.Generator().manual_seed(s)) for s in range(6)
    ]
    assert len({bytes(w.numpy()) for w in per_window}) > 1


def test_a_shift_moves_a_marked_pixel_by_at_most_shift_px_and_keeps_a_flat_image_flat():
    x = torch.full((32, 1, 15, 15, 3), 40, dtype=torch.uint8)
    assert torch.equal(augment_frames(x, 4, 0.0, torch.Generator().manual_seed(0)), x)  # replicate padding
    x[:, :, 7, 7] = 250
    y = augment_frames(x, 4, 0.0, torch.Generator().manual_seed(0))
    moves = []
    for i in range(32):
        rows, cols = torch.nonzero(y[i, 0, :, :, 0] == 250, as_tuple=True)
        assert len(rows) == 1
        moves.append((int(rows[0]) - 7, int(cols[0]) - 7))
    assert max(max(abs(a), abs(b)) for a, b in moves) <= 4 and len(set(moves)) > 5


def test_the_colour_jitter_stays_in_its_bounds():
    x = torch.full((64, 1, 8, 8, 3), 128, dtype=torch.uint8)
    y = augment_frames(x, 0, 1.0, torch.Generator().manual_seed(0)).float() / 255.0
    # flat grey 0.502: contrast leaves it, gains × (1 ± 0.2), brightness ± 0.2
    lo, hi = 0.502 * 0.8 - 0.2, 0.502 * 1.2 + 0.2
    assert y.min() >= lo - 1 / 255 and y.max() <= hi + 1 / 255
    assert y.std() > 0.05  # the draws spread
    channel_means = y.mean(dim=(1, 2, 3))  # [64, 3]: the gains differ per channel
    assert (channel_means.max(-1).values - channel_means.min(-1).values).max() > 0.05
