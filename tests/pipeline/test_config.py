"""Config files of ``qdgset generate``: TOML and YAML, defaults, and one clear message per mistake."""

from __future__ import annotations

import pytest

from qdgset.errors import ConfigError
from qdgset.pipeline.config import default_config, load_config, parse_config
from qdgset.pipeline.seeds import object_seed

FULL_TOML = """
seed = 7
protocol = "qdg-shake"
method = "contact-me-scs"
budget = 1234
dr_trials = 4
limit = 2
masses = { box_a = 0.2 }

[augmentation]
count = 3
range = [0.6, 1.4]

[transfer]
threshold = 100
continue_budget = 50

[[sources]]
kind = "folder"
root = "meshes"
limit = 5

[[sources]]
kind = "builtin"
options = { names = ["cube_5cm"] }
"""

FULL_YAML = """
seed: 7
protocol: qdg-shake
method: contact-me-scs
budget: 1234
dr_trials: 4
limit: 2
masses: {box_a: 0.2}
augmentation: {count: 3, range: [0.6, 1.4]}
transfer: {threshold: 100, continue_budget: 50}
sources:
  - {kind: folder, root: meshes, limit: 5}
  - kind: builtin
    options: {names: [cube_5cm]}
"""


@pytest.mark.parametrize("ext,text", [(".toml", FULL_TOML), (".yaml", FULL_YAML)])
def test_full_config(tmp_path, ext, text):
    (tmp_path / "meshes").mkdir()
    p = tmp_path / f"job{ext}"
    p.write_text(text)
    c = load_config(p)
    assert (c.seed, c.budget, c.dr_trials, c.limit, c.augmentations) == (7, 1234, 4, 2, 3)
    assert c.augmentation_range == (0.6, 1.4)
    assert (c.transfer_threshold, c.continue_budget) == (100, 50)
    assert c.masses == {"box_a": 0.2}
    assert [s.kind for s in c.sources] == ["folder", "builtin"]
    assert c.sources[0].root == str(tmp_path / "meshes")  # relative to the config file
    assert c.sources[0].limit == 5 and c.sources[1].options == {"names": ["cube_5cm"]}


def test_toml_and_yaml_agree(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "a.toml").write_text(FULL_TOML)
    (tmp_path / "a.yml").write_text(FULL_YAML)
    a, b = load_config(tmp_path / "a.toml"), load_config(tmp_path / "a.yml")
    assert a.result_settings() == b.result_settings() and a.settings_hash() == b.settings_hash()
    assert a.sources == b.sources


def test_defaults():
    c = parse_config({})
    assert c.threshold == 500 and c.augmentation_range == (0.5, 1.5) and c.continue_budget == 0  # budget 5000
    assert c.sources[0].kind == "builtin"
    d = default_config()
    assert d.is_default and d.report and d.augmentations >= 1
    # the transfer threshold follows the budget unless set: 500 at 5000 trials, in proportion
    assert d.threshold == round(500 * d.budget / 5000) and d.result_settings()["transfer_threshold"] == d.threshold
    assert parse_config({"budget": 1000}).threshold == 100
    assert parse_config({"budget": 1000, "transfer": {"threshold": "auto"}}).threshold == 100
    assert parse_config({"budget": 1000, "transfer": {"threshold": 42}}).threshold == 42
    assert parse_config({"budget": 1}).threshold == 1
    assert d.with_seed(5).seed == 5 and d.with_seed(None).seed == d.seed


@pytest.mark.parametrize(
    "data,needle",
    [
        ({"budjet": 10}, "unknown key 'budjet'"),
        ({"budget": 0}, "budget must be >= 1"),
        ({"budget": "many"}, "budget must be an integer"),
        ({"seed": -1}, "seed must be >= 0"),
        ({"method": "contact-me-xyz"}, "unknown search method"),
        ({"protocol": "wobble"}, "unknown protocol"),
        ({"keep": "some"}, "keep must be one of"),
        ({"augmentation": {"count": 2, "range": [1.5, 0.5]}}, "0 < lo <= hi"),
        ({"augmentation": {"range": [0.5]}}, "augmentation.range must be [lo, hi]"),
        ({"augmentation": {"cnt": 2}}, "unknown key 'cnt'"),
        ({"transfer": {"threshold": -3}}, "transfer.threshold must be >= 0"),
        ({"sources": [{"root": "/x"}]}, "kind is missing"),
        ({"sources": [{"kind": "ycb"}]}, "needs a root folder"),
        ({"sources": [{"kind": "nope", "root": "/x"}]}, "unknown kind 'nope'"),
        ({"sources": [{"kind": "folder", "root": "/x", "options": 3}]}, "options must be a table"),
        ({"sources": []}, "sources is empty"),
        ({"masses": {"a": -1}}, "must be a positive"),
        ({"masses": "missing.json"}, "no such mass table"),
        ([1, 2], "must be a table of settings"),
    ],
)
def test_config_errors_are_clear(data, needle):
    with pytest.raises(ConfigError) as exc:
        parse_config(data, name="job.toml")
    assert needle in str(exc.value)
    assert str(exc.value).startswith("job.toml")


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: [1, 2\nbudget: 3\n")
    with pytest.raises(ConfigError, match=r"not valid YAML at line \d+"):
        load_config(bad)
    other = tmp_path / "job.json"
    other.write_text("{}")
    with pytest.raises(ConfigError, match="must be TOML"):
        load_config(other)


def test_cli_reports_config_error_in_one_line(tmp_path, capsys):
    from qdgset.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('budget = 10\nmethodd = "x"\n')
    assert main(["generate", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown key 'methodd'" in err[0] and err[0].startswith("qdgset generate: error:")
    assert not (tmp_path / "out").exists()


def test_object_seeds_depend_on_name_not_order():
    assert object_seed(0, "mug") == object_seed(0, "mug")
    assert object_seed(0, "mug") != object_seed(1, "mug")
    assert object_seed(0, "mug") != object_seed(0, "mug_aug000")
    assert 0 <= object_seed(123, "x") < 2**31


def test_scheduler_without_the_cluster_extra_is_a_clear_error(monkeypatch):
    import sys

    from qdgset.pipeline.executors import make_executor

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed
    with pytest.raises(ConfigError, match=r"pip install 'qdgset\[cluster\]'"):
        make_executor(scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(ConfigError, match="--workers must be >= 0"):
        make_executor(workers=-1)


def test_the_stored_protocol_names_its_version():
    """A bare protocol name means its latest version: the catalog must record which one, so that a
    dataset begun under qdg-shake@1 refuses to resume under @2 instead of mixing their labels."""
    from qdgset.sim.protocol import DEFAULT_PROTOCOL

    bare = parse_config({"protocol": "qdg-shake"})
    assert bare.result_settings()["protocol"] == DEFAULT_PROTOCOL == "qdg-shake@4"
    old = parse_config({"protocol": "qdg-shake@1"})
    assert old.result_settings()["protocol"] == "qdg-shake@1"
    assert old.settings_hash() != bare.settings_hash()
    assert parse_config({}).result_settings()["protocol"] == DEFAULT_PROTOCOL
