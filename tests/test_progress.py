"""Progress: plain periodic lines with an ETA off a terminal, a rich bar on one."""

from __future__ import annotations

import io

import pytest

from dexray.cluster.progress import progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_when_not_a_tty():
    out = io.StringIO()
    with progress(10, "collect", every_s=0.0, stream=out) as bar:
        for i in range(4):
            bar.advance(2, loss=1.0 / (i + 1))
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("collect: 0/10 (0%)")
    assert "eta" in lines[1] and "loss=1" in lines[1]
    assert lines[-1].startswith("collect: 8/10 (80%)") and "loss=0.25" in lines[-1]
    assert len(lines) == 6  # start, one per advance (every_s=0), end


def test_plain_lines_are_rate_limited_and_unknown_total_has_no_eta():
    out = io.StringIO()
    with progress(None, "scan", every_s=3600.0, stream=out) as bar:
        for _ in range(100):
            bar.advance()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and lines[-1].startswith("scan: 100 elapsed") and "eta" not in lines[-1]


def test_rich_bar_on_a_tty():
    out = _Tty()
    with progress(5, "train", stream=out) as bar:
        bar.advance(5, reward=2.5)
    text = out.getvalue()
    assert "train" in text and "5/5" in text and "reward=2.5" in text


def test_no_final_line_after_an_error():
    out = io.StringIO()
    with pytest.raises(ValueError), progress(3, "x", stream=out) as bar:
        bar.advance()
        raise ValueError
    assert out.getvalue().splitlines() == ["x: 0/3 (0%) elapsed 0:00:00"]


def test_resumed_work_counts_towards_total_but_not_the_rate(monkeypatch):
    import dexray.cluster.progress as mod

    clock = iter([0.0, 0.0, 0.0, 10.0, 10.0, 10.0, 10.0])
    monkeypatch.setattr(mod.time, "monotonic", lambda: next(clock))
    out = io.StringIO()
    with progress(100, "train", every_s=0.0, stream=out, start=90) as bar:
        bar.advance(5)  # 5 units in 10 s: 5 left → eta 10 s (not 0.6 s, as 95 units in 10 s would give)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("train: 90/100 (90%)")
    assert lines[1].startswith("train: 95/100 (95%)") and "eta 0:00:10" in lines[1]
