"""The YAML reader's limits (issue 14): each refusal is a one-line SpecError, fast."""

from __future__ import annotations

import os
import time

import pytest

from homdisc_cli.errors import SpecError
from homdisc_cli.spec.config import load_spec
from homdisc_cli.spec.yamlfile import MAX_DEPTH, parse_yaml, read_yaml


def bomb(levels: int, width: int = 9) -> str:
    lines = ["a0: &a0 [" + ", ".join(["x"] * width) + "]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "\n".join(lines) + f"\nname: *a{levels - 1}\n"


@pytest.mark.parametrize("levels", [8, 10, 30])
def test_alias_bomb_refused_quickly(levels):
    text = bomb(levels)
    assert len(text) < 3000
    t0 = time.process_time()
    with pytest.raises(SpecError, match="expands to more than"):
        parse_yaml(text, "b.yaml")
    assert time.process_time() - t0 < 5  # generous: a linear walk, not an expansion


def test_shared_aliases_within_limits_are_fine():
    data = parse_yaml("x: &r [1, 2]\ny: [*r, *r]\n")
    assert data == {"x": [1, 2], "y": [[1, 2], [1, 2]]}


def test_duplicate_key_found_once_even_behind_aliases():
    with pytest.raises(SpecError, match="duplicate key 'b' at line 4"):
        parse_yaml("a: &m {x: 1}\nc: [*m, *m]\nb: 1\nb: 2\n", "s.yaml")
    with pytest.raises(SpecError, match="duplicate key 'x' at line 1"):
        parse_yaml("a: &m {x: 1, x: 2}\nb: *m\n")


@pytest.mark.parametrize("depth", [MAX_DEPTH + 1, 500, 5000])
def test_deep_nesting_refused(depth):
    with pytest.raises(SpecError, match=f"nested deeper than {MAX_DEPTH}"):
        parse_yaml("A: " + "[" * depth + "]" * depth + "\n", "d.yaml")
    with pytest.raises(SpecError, match="nested deeper"):
        parse_yaml("A:\n" + "".join("  " * i + "- \n" for i in range(1, min(depth, 300))), "d.yaml")


def test_brackets_in_quotes_and_comments_do_not_count():
    text = "name: '" + "[" * 100 + "'\n# " + "{" * 100 + "\nx: \"" + "[" * 100 + "\"\n"
    assert parse_yaml(text)["name"] == "[" * 100


def test_nesting_within_limit_reads():
    d = MAX_DEPTH - 2
    assert parse_yaml("A: " + "[" * d + "]" * d)["A"] is not None


@pytest.mark.parametrize("text", ["h: 1:30", "h: 0x10", "h: 1_000", "h: 017",
                                  "h: 0b101", "h: 1:30.5", "h: -0x1", "h: 1_0.5"])
def test_yaml11_number_forms_refused(text):
    with pytest.raises(SpecError, match="YAML 1.1 number form"):
        parse_yaml(text, "s.yaml")


@pytest.mark.parametrize("text,value", [("h: 1e-9", 1e-9), ("h: 0.05", 0.05), ("h: 0", 0),
                                        ("h: '1:30'", "1:30"), ("h: -12", -12),
                                        ("h: 1.5e+3", 1500.0), ("h: 10", 10)])
def test_plain_numbers_and_quoted_text_read(text, value):
    assert parse_yaml(text)["h"] == value


def test_long_list_refused():
    with pytest.raises(SpecError, match="list with more than"):
        parse_yaml("x: [" + ",".join(["1"] * 10_001) + "]")


def test_non_regular_files_refused(tmp_path):
    fifo = tmp_path / "f.yaml"
    os.mkfifo(fifo)
    with pytest.raises(SpecError, match="not a regular file"):
        read_yaml(fifo)
    with pytest.raises(SpecError, match="not a regular file"):
        load_spec("/dev/zero")
    with pytest.raises(SpecError, match="is a directory"):
        read_yaml(tmp_path)
    with pytest.raises(SpecError, match="no such file"):
        read_yaml(tmp_path / "missing.yaml")


def test_large_file_refused_unless_allowed(tmp_path):
    p = tmp_path / "big.yaml"
    p.write_text("x: [" + ",".join(["1.23456789012345678901234567890"] * 40_000) + "]\n")
    assert p.stat().st_size > 2**20
    with pytest.raises(SpecError, match="byte limit"):
        read_yaml(p)
    assert len(read_yaml(p, allow_large=True)["x"]) == 40_000


def test_python_tags_never_run():
    with pytest.raises(SpecError, match="unsupported YAML tag"):
        parse_yaml("x: !!python/object/apply:os.system ['true']", "s.yaml")


def test_not_utf8(tmp_path):
    p = tmp_path / "b.yaml"
    p.write_bytes(b"name: \xff\xfe\n")
    with pytest.raises(SpecError, match="not a UTF-8"):
        read_yaml(p)
