"""The project's YAML reader: PyYAML's safe loader, except that a key given twice in one mapping is an error."""

import pytest

from trifinger_mj.paths import data_dir
from trifinger_mj.yaml_files import YamlFileError, load_yaml, parse_yaml

pytestmark = pytest.mark.unit


def test_a_plain_document_reads_as_the_safe_loader_reads_it():
    assert parse_yaml("a: 1\nb: {c: [1, 2]}\nd: null\n") == {"a": 1, "b": {"c": [1, 2]}, "d": None}


@pytest.mark.parametrize("text, message", [
    ("seeds: [0]\nseeds: [1]\n", "f.yaml: line 2: duplicate key 'seeds' (first on line 1)"),
    ("conditions:\n  scratch: {a: 1}\n  whole: {}\n  scratch: {a: 2}\n",
     "f.yaml: line 4: duplicate key 'scratch' (first on line 2)"),
    ("a: {b: 1, b: 2}\n", "f.yaml: line 1: duplicate key 'b'"),
    ("a: [1,\n", "f.yaml: line 2: "),
])
def test_a_duplicate_key_or_bad_syntax_names_the_file_and_line(text, message):
    with pytest.raises(YamlFileError) as err:
        parse_yaml(text, "f.yaml")
    assert str(err.value).startswith(message)


def test_the_same_key_in_two_mappings_and_merge_overrides_are_allowed():
    assert parse_yaml("a: {x: 1}\nb: {x: 2}\n") == {"a": {"x": 1}, "b": {"x": 2}}
    assert parse_yaml("base: &b {x: 1, y: 2}\nc:\n  <<: *b\n  x: 3\n")["c"] == {"x": 3, "y": 2}


def test_a_file_of_foreign_bytes_is_one_error(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_bytes(bytes(range(128, 256)))
    with pytest.raises(YamlFileError, match=r"x.yaml: not a text file"):
        load_yaml(path)


def test_every_shipped_yaml_file_has_unique_keys():
    files = [*data_dir("conf").rglob("*.yaml"), *data_dir("assets").rglob("*.yaml")]
    assert len(files) > 20
    for path in files:
        load_yaml(path)  # raises on a duplicate key
