"""Typed configs: YAML merge into defaults, dotted overrides, validation errors, JSON round trip."""

from __future__ import annotations

import dataclasses
import json
from typing import Literal

import pytest

from longhot_mjx.config import config_from_dict, load_config, save_config_json, to_dict
from longhot_mjx.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Rewards:
    success: float = 3.0
    slack: float = -0.01


@dataclasses.dataclass(frozen=True)
class Env:
    level: Literal["default", "hard", "harder"] = "default"
    num_objects: int = 4
    resolution: tuple[int, int] = (64, 64)
    early_termination: bool = False
    rewards: Rewards = dataclasses.field(default_factory=Rewards)


@dataclasses.dataclass(frozen=True)
class Train:
    name: str = "nomap"
    lr: float = 2.5e-4
    seeds: list[int] = dataclasses.field(default_factory=lambda: [0])
    widths: tuple[int, ...] = (32, 64, 32)
    notes: str | None = None
    extra: dict[str, float] = dataclasses.field(default_factory=dict)
    env: Env = dataclasses.field(default_factory=lambda: Env(num_objects=6))


@dataclasses.dataclass(frozen=True)
class Required:
    steps: int
    tag: str = "x"


def write(tmp_path, text: str, name: str = "cfg.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_defaults_only():
    assert load_config(Train) == Train()


def test_nested_merge_keeps_unmentioned_defaults(tmp_path):
    path = write(tmp_path, "lr: 1.0e-3\nenv:\n  level: hard\n  rewards:\n    slack: -0.05\n")
    cfg = load_config(Train, path)
    assert cfg.lr == 1e-3
    assert cfg.env.level == "hard"
    assert cfg.env.rewards == Rewards(success=3.0, slack=-0.05)
    # The outer default's nested value (num_objects=6), not Env's own default (4), is merged into.
    assert cfg.env.num_objects == 6
    assert cfg.env.resolution == (64, 64) and cfg.name == "nomap"


def test_conversions(tmp_path):
    path = write(tmp_path, "lr: 1\nwidths: [8, 16]\nenv: {resolution: [128, 128]}\nextra: {a: 2}\n")
    cfg = load_config(Train, path)
    assert cfg.lr == 1.0 and isinstance(cfg.lr, float)
    assert cfg.widths == (8, 16) and cfg.env.resolution == (128, 128)
    assert cfg.extra == {"a": 2.0}
    # YAML 1.1 reads 1e-3 (no dot) as a string; float fields accept it.
    assert load_config(Train, overrides=["lr=1e-3"]).lr == 1e-3


def test_empty_file_gives_defaults(tmp_path):
    assert load_config(Train, write(tmp_path, "")) == Train()


def test_overrides_apply_after_file_and_in_order(tmp_path):
    path = write(tmp_path, "name: file\nenv: {num_objects: 2}\n")
    cfg = load_config(
        Train,
        path,
        overrides=["env.num_objects=8", "env.rewards.success=5", "seeds=[1, 2, 3]", "name=a", "name=b"],
    )
    assert cfg.env.num_objects == 8
    assert cfg.env.rewards.success == 5.0
    assert cfg.seeds == [1, 2, 3]
    assert cfg.name == "b"
    assert load_config(Train, overrides=["notes=null"]).notes is None
    assert load_config(Train, overrides=["notes=hello world"]).notes == "hello world"
    assert load_config(Train, overrides=["env.early_termination=true"]).env.early_termination is True


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("lr: fast\n", "'lr'"),
        ("name: 3\n", "'name'"),
        ("seeds: 3\n", "'seeds'"),
        ("seeds: [1, two]\n", "'seeds[1]'"),
        ("widths: [1.5]\n", "'widths[0]'"),
        ("env: {num_objects: 4.5}\n", "'env.num_objects'"),
        ("env: {num_objects: true}\n", "'env.num_objects'"),
        ("env: {early_termination: 1}\n", "'env.early_termination'"),
        ("env: {level: easy}\n", "'env.level'"),
        ("env: {resolution: [64, 64, 3]}\n", "'env.resolution'"),
        ("env: {rewards: {success: [1]}}\n", "'env.rewards.success'"),
        ("env: 5\n", "'env'"),
        ("extra: {a: b}\n", "'extra.a'"),
    ],
)
def test_wrong_type_names_key_and_file(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_config(Train, path)
    assert key in str(err.value)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    ("text", "key"),
    [("lrate: 1.0\n", "'lrate'"), ("env: {levle: hard}\n", "'env.levle'"), ("env: {rewards: {x: 1}}\n", "x")],
)
def test_unknown_key_names_key_and_file(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match="unknown key") as err:
        load_config(Train, path)
    assert key in str(err.value) and str(path) in str(err.value)


def test_unknown_key_suggests_a_close_one(tmp_path):
    with pytest.raises(ConfigError, match="did you mean 'env.level'"):
        load_config(Train, write(tmp_path, "env: {levle: hard}\n"))


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("env.num_objects=many", "'env.num_objects'"),
        ("env.nope=1", "'env.nope'"),
        ("lr.sub=1", "'lr'"),
        ("seeds=[1,", "'seeds'"),
    ],
)
def test_bad_override_names_key_and_override(override, key):
    with pytest.raises(ConfigError) as err:
        load_config(Train, overrides=[override])
    msg = str(err.value)
    assert key in msg and repr(override) in msg


@pytest.mark.parametrize("override", ["env.num_objects", "=3", "env..x=1", "env.=1"])
def test_malformed_override(override):
    with pytest.raises(ConfigError, match="malformed") as err:
        load_config(Train, overrides=[override])
    assert repr(override) in str(err.value)


def test_type_error_blames_the_last_source(tmp_path):
    path = write(tmp_path, "env: {num_objects: 2}\n")
    # The bad value comes from the override, not from the file that set the key before.
    with pytest.raises(ConfigError, match=r"override 'env.num_objects=x'.*'env.num_objects'"):
        load_config(Train, path, overrides=["env.num_objects=x"])


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(Train, tmp_path / "missing.yaml")
    bad = write(tmp_path, "lr: [1, 2\n", "bad.yaml")
    with pytest.raises(ConfigError, match="not valid YAML") as err:
        load_config(Train, bad)
    assert str(bad) in str(err.value)
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_config(Train, write(tmp_path, "- 1\n- 2\n", "list.yaml"))


def test_required_field(tmp_path):
    with pytest.raises(ConfigError, match="'steps': missing"):
        load_config(Required)
    assert load_config(Required, write(tmp_path, "steps: 10\n")) == Required(steps=10)
    assert load_config(Required, overrides=["steps=3"]).steps == 3


def test_yaml_does_not_run_code(tmp_path):
    path = write(tmp_path, "name: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(Train, path)


def test_to_dict_is_json_ready_and_round_trips(tmp_path):
    cfg = load_config(Train, overrides=["env.level=harder", "extra={b: 1.5}", "notes=x"])
    d = to_dict(cfg)
    assert d["widths"] == [32, 64, 32] and d["env"]["resolution"] == [64, 64]
    assert json.loads(json.dumps(d)) == d
    assert config_from_dict(Train, d) == cfg
    assert config_from_dict(Train, json.loads(json.dumps(d))) == cfg


def test_config_from_dict_validates():
    with pytest.raises(ConfigError, match=r"saved\.json: key 'env\.num_objects'"):
        config_from_dict(Train, {"env": {"num_objects": "4"}}, source="saved.json")
    with pytest.raises(ConfigError, match="unknown key 'bogus'"):
        config_from_dict(Train, {"bogus": 1})


def test_save_config_json_is_atomic_and_loadable(tmp_path):
    cfg = Train(name="saved", env=Env(level="hard"))
    path = save_config_json(cfg, tmp_path / "run" / "config.json")
    assert json.loads(path.read_text()) == to_dict(cfg)
    assert [p.name for p in path.parent.iterdir()] == ["config.json"]  # no temp file left behind
    # The JSON file is valid YAML too, so it loads back through load_config.
    assert load_config(Train, path) == cfg
    save_config_json(Train(), path)  # overwrite in place
    assert load_config(Train, path) == Train()
