"""The evaluation's aggregates (ratios, best-on-every-song, table order) and the raster colours."""

import numpy as np
import pytest

from dexray.cluster.piano_eval import _best_everywhere, _ratio, _ratio_of_means, table
from dexray.cluster.piano_plots import COLOURS, raster_image


def _m(f1):
    return {"f1": f1, "precision": 1.0, "recall": f1}


PER_SONG = {
    "twinkle": {"sim": _m(0.7), "pi_sim_open_loop": _m(0.4), "refined": _m(0.6), "handelbot": _m(0.8)},
    "prelude": {
        "sim": _m(0.9),
        "pi_sim_open_loop": _m(0.1),
        "pi_sim_closed_loop": _m(0.2),
        "handelbot": _m(0.5),
    },
}


def test_ratios():
    assert _ratio(PER_SONG, "handelbot", ["pi_sim_open_loop"]) == pytest.approx((2.0 + 5.0) / 2)
    # the stricter reading divides by the better sim-only deployment (songs with both rows only)
    assert _ratio(PER_SONG, "handelbot", ["pi_sim_open_loop", "pi_sim_closed_loop"]) == pytest.approx(2.5)
    assert _ratio_of_means(PER_SONG, "handelbot", "pi_sim_open_loop") == pytest.approx(0.65 / 0.25)
    assert _best_everywhere(PER_SONG)  # "sim" is not a rig method and does not count
    worse = {**PER_SONG, "ode": {"refined": _m(0.7), "handelbot": _m(0.6), "handelbot-p0": _m(0.9)}}
    assert not _best_everywhere(worse)
    only_ablation = {"ode": {"handelbot": _m(0.6), "handelbot-p0": _m(0.9)}}
    assert _best_everywhere(only_ablation)  # ablations are not rivals


def test_table_lists_methods_in_the_papers_order():
    text = table(PER_SONG).splitlines()
    assert text[0] == "| method | twinkle | prelude | mean F1 |"
    rows = [line.split("|")[1].strip() for line in text[2:]]
    assert rows[0] == "π_sim in simulation" and rows[-1].startswith("HandelBot")
    assert "—" in text[2 + rows.index("refinement only (HandelBot w/o ResRL)")]


def test_raster_colours():
    pressed = np.zeros((3, 88), bool)
    goal = np.zeros((3, 88), bool)
    pressed[0, 40] = goal[0, 40] = True  # correct
    pressed[1, 41] = True  # wrong
    goal[2, 40] = True  # missed
    img = raster_image(pressed, goal, np.array([41, 40]))
    assert img.shape == (2, 3, 3)
    assert tuple(img[1, 0]) == COLOURS["correct"] and tuple(img[0, 1]) == COLOURS["wrong"]
    assert tuple(img[1, 2]) == COLOURS["missed"] and tuple(img[0, 0]) == (1.0, 1.0, 1.0)


def test_eval_cache_reuses_only_an_unchanged_artifact(tmp_path):
    import os
    from dataclasses import replace
    from types import SimpleNamespace

    from dexray.cluster.piano import PianoConfig
    from dexray.cluster.piano_stages import EvalCache

    run = SimpleNamespace(path=tmp_path)
    art = tmp_path / "stage2" / "handelbot" / "residual.npz"
    art.parent.mkdir(parents=True)
    art.write_bytes(b"weights v1")
    cfg = PianoConfig()
    cache = EvalCache(cfg, run, episodes=5)
    assert cache.get("handelbot") is None
    raster = np.zeros((4, 88), bool)
    raster[1, 40] = True
    cache.put("handelbot", {"f1": 0.5, "precision": 0.6, "recall": 0.4}, raster)
    metrics, got = cache.get("handelbot")
    assert metrics["f1"] == 0.5 and got.dtype == bool and got[1, 40] and got.sum() == 1
    assert EvalCache(cfg, run, episodes=3).get("handelbot") is None  # another episode count
    other = PianoConfig()
    other.rig.gap = replace(other.rig.gap, kp_scale=0.5)
    assert EvalCache(other, run, episodes=5).get("handelbot") is None  # another rig
    patient = PianoConfig()
    patient.rig.rig = replace(
        patient.rig.rig, safety=replace(patient.rig.rig.safety, midi_timeout_s=30.0), step_timeout_s=90.0
    )
    assert EvalCache(patient, run, episodes=5).get("handelbot") is not None  # wall-time watchdogs only
    st = art.stat()
    art.write_bytes(b"weights v2")  # Stage 2 ran again
    os.utime(art, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert cache.get("handelbot") is None
