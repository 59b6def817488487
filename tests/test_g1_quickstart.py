"""The quickstart's G1 segment: the student-view picture, and (slow) the shipped teacher and student on
the rig."""

import json

import numpy as np
import pytest
from matplotlib.image import imread

from dexray.cluster.g1_quickstart import g1_segment, plot_student_views


def test_student_views_show_five_different_looks(tmp_path):
    path = plot_student_views(tmp_path / "views.png")
    img = imread(path)[..., :3]
    assert img.shape[1] > 4 * img.shape[0]  # five panels side by side
    # the panels differ: split the picture into fifths and compare their mean colours
    panels = np.array_split(img[img.shape[0] // 5 :], 5, axis=1)
    means = np.array([p.reshape(-1, 3).mean(axis=0) for p in panels])
    gaps = np.abs(means[:, None] - means[None]).sum(-1)[np.triu_indices(5, 1)]
    assert gaps.min() > 0.01, gaps


@pytest.mark.slow
def test_segment_runs_a_cycle_on_the_rig(tmp_path):
    """Measured: 1 of 1 cycle, 18.7 s per cycle, 3,494 MCAP messages on 8 channels, in 37 s of wall time."""
    run = g1_segment(str(tmp_path))
    result = json.loads((run / "hil.json").read_text())
    assert result["cycles_succeeded"] == result["cycles_attempted"] == 1, result
    assert result["safety"]["state"] == "ok"
    assert (run / "recordings" / "rig.mcap").stat().st_size > 0 and len(result["channels"]) == 8
    assert (run / "plots" / "student_views.png").is_file() and (run / "report.md").is_file()
    student = json.loads((run / "hil-student.json").read_text())
    assert student["policy_kind"] == "student" and student["episodes"] == 1
    assert student["safety"]["state"] == "ok" and student["channels"]["dexray/g1/camera/rgb"] > 100
    assert "## student" in (run / "report.md").read_text()
