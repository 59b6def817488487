"""Config merging: defaults < YAML < --set, with typed coercion and errors that name the key."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest
import yaml

from dexray.cluster.config import config_from_dict, config_to_dict, load_config, save_config
from dexray.cluster.errors import UserError


@dataclass
class Optim:
    lr: float = 3e-4
    betas: tuple[float, float] = (0.9, 0.999)


@dataclass
class Cfg:
    name: str = "run"
    steps: int = 1000
    use_gpu: bool = False
    hidden: tuple[int, ...] = (64, 64)
    tags: list[str] = field(default_factory=list)
    device: str | None = None
    mode: Literal["sync", "async"] = "sync"
    out: Path = Path("runs")
    weights: dict[str, float] = field(default_factory=dict)
    optim: Optim = field(default_factory=Optim)


def _yaml(tmp_path: Path, data: object) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_defaults_without_file_or_overrides():
    assert load_config(Cfg) == Cfg()


def test_yaml_merges_into_nested_defaults(tmp_path):
    cfg = load_config(Cfg, _yaml(tmp_path, {"optim": {"lr": 0.001}, "hidden": [32, 32, 32], "tags": ["a"]}))
    assert cfg.optim == Optim(lr=0.001, betas=(0.9, 0.999))
    assert cfg.hidden == (32, 32, 32) and isinstance(cfg.hidden, tuple)
    assert cfg.tags == ["a"]
    assert cfg.steps == 1000


def test_set_overrides_win_over_yaml_and_are_coerced(tmp_path):
    path = _yaml(tmp_path, {"steps": 5, "optim": {"lr": 0.5}})
    cfg = load_config(
        Cfg,
        path,
        [
            "optim.lr=1e-3",  # YAML 1.1 reads this as a string
            "steps=1e6",
            "name=1.10",  # str fields keep the text verbatim
            "use_gpu=true",
            "device=cpu",
            "hidden=[8, 8]",
            "optim.betas=[0.5, 0.6]",
            "weights.a=0.5",
            "mode=async",
            "out=/tmp/x",
        ],
    )
    assert cfg.optim.lr == pytest.approx(1e-3)
    assert cfg.steps == 1_000_000 and isinstance(cfg.steps, int)
    assert cfg.name == "1.10"
    assert cfg.use_gpu is True
    assert cfg.device == "cpu"
    assert cfg.hidden == (8, 8)
    assert cfg.optim.betas == (0.5, 0.6)
    assert cfg.weights == {"a": 0.5}
    assert cfg.mode == "async"
    assert cfg.out == Path("/tmp/x")
    assert load_config(Cfg, overrides=["device=cpu", "device=null"]).device is None


def test_set_mapping_value_merges_into_section():
    cfg = load_config(Cfg, overrides=["optim={lr: 0.01}"])
    assert cfg.optim == Optim(lr=0.01)


def test_unknown_yaml_key_names_full_dotted_key_and_suggests(tmp_path):
    path = _yaml(tmp_path, {"optim": {"lrr": 0.1}})
    with pytest.raises(UserError) as e:
        load_config(Cfg, path)
    msg = str(e.value)
    assert "'optim.lrr'" in msg and "'optim.lr'" in msg and str(path) in msg


@pytest.mark.parametrize(
    ("override", "key"),
    [("optim.lrr=1", "optim.lrr"), ("optimm.lr=1", "optimm"), ("stepz=3", "stepz")],
)
def test_unknown_set_key_names_key(override, key):
    with pytest.raises(UserError, match=re.escape(f"'{key}'")):
        load_config(Cfg, overrides=[override])


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("steps=abc", "steps"),
        ("steps=1.5", "steps"),
        ("use_gpu=3", "use_gpu"),
        ("optim.betas=[1]", "optim.betas"),
        ("hidden=[a, b]", "hidden[0]"),
        ("mode=fast", "mode"),
        ("optim.lr=[1]", "optim.lr"),
        ("optim=3", "optim"),
    ],
)
def test_type_errors_name_key(override, key):
    with pytest.raises(UserError, match=re.escape(f"'{key}'")):
        load_config(Cfg, overrides=[override])


def test_malformed_inputs_are_user_errors(tmp_path):
    with pytest.raises(UserError, match="key.path=value"):
        load_config(Cfg, overrides=["steps"])
    with pytest.raises(UserError, match="not a section"):
        load_config(Cfg, overrides=["optim.lr.x=1"])
    with pytest.raises(UserError, match="not found"):
        load_config(Cfg, tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("optim: [1, 2\n")
    with pytest.raises(UserError, match="malformed YAML"):
        load_config(Cfg, bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(UserError, match="mapping"):
        load_config(Cfg, bad)


def test_save_and_reload_round_trips(tmp_path):
    cfg = load_config(Cfg, overrides=["hidden=[1, 2]", "weights.w=2", "device=cpu", "optim.lr=0.1"])
    d = config_to_dict(cfg)
    assert d["hidden"] == [1, 2] and d["out"] == "runs"
    path = save_config(cfg, tmp_path / "run" / "config.yaml")
    assert load_config(Cfg, path) == cfg
    assert config_from_dict(Cfg, d) == cfg
    assert [p.name for p in path.parent.iterdir()] == ["config.yaml"]


@dataclass
class Needs:
    seed: int
    optim: Optim | None = None


def test_required_fields_and_optional_sections():
    with pytest.raises(UserError, match="missing required config key 'seed'"):
        config_from_dict(Needs, {})
    cfg = config_from_dict(Needs, {"seed": 3, "optim": {"lr": 0.2}})
    assert cfg == Needs(seed=3, optim=Optim(lr=0.2))
    assert load_config(Needs, overrides=["seed=1"]).optim is None
