"""A contact sheet: one PNG with every hand (open and half-closed) and every library object.

MUJOCO_GL=egl python -m dexray.assets.objects.sheet sheet.png
"""

from __future__ import annotations

import sys

import numpy as np

from dexray.assets.hands import list_hands, load_hand
from dexray.assets.hands.render import render
from dexray.assets.objects import list_objects, load_object
from dexray.assets.objects.scene import compile_scene


def _label(img: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    ImageDraw.Draw(im).text((6, 4), text, fill=(20, 20, 20))
    return np.asarray(im)


def render_contact_sheet(path: str, tile: int = 240, cols: int = 6) -> np.ndarray:
    """Render the sheet to ``path`` (PNG) and return it as an array."""
    tiles = []
    for name in list_hands():
        hand = load_hand(name, root="fixed")
        lo, hi = hand.config.lower(), hand.config.upper()
        qs = {"open": hand.rest_q(), "40%": lo + 0.4 * (hi - lo)}
        for label, q in qs.items():
            qpos = hand.model.qpos0.copy()
            qpos[hand.qpos_adr] = q
            img = render(hand.model, qpos, width=tile, height=tile, azimuth=150, elevation=-25)
            tiles.append(_label(img, f"{name} ({hand.dof} DoF) {label}"))
    for oid in list_objects():
        obj = load_object(oid)
        model = compile_scene(None, [(obj, (0, 0, 0), (1, 0, 0, 0))])
        img = render(model, width=tile, height=tile, azimuth=135, elevation=-30)
        mm = np.round(obj.extents * 1000).astype(int)
        tiles.append(_label(img, f"{oid} [{obj.category}] {mm[0]}x{mm[1]}x{mm[2]} mm"))
    while len(tiles) % cols:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.concatenate(tiles[i : i + cols], 1) for i in range(0, len(tiles), cols)]
    sheet = np.concatenate(rows, 0)
    from PIL import Image

    Image.fromarray(sheet).save(path)
    return sheet


if __name__ == "__main__":
    render_contact_sheet(sys.argv[1] if len(sys.argv) > 1 else "contact_sheet.png")
