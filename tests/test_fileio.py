"""Atomic writes keep the old file on failure and leave no temporary files behind."""

from __future__ import annotations

import os

import pytest

from ecnn.errors import DataError
from ecnn.fileio import atomic_path, read_json, write_json


def test_failed_write_keeps_old_content(tmp_path):
    target = tmp_path / "out.json"
    write_json(target, {"a": 1})
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert read_json(target) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_read_json_errors_name_the_file(tmp_path):
    with pytest.raises(DataError, match="nope.json"):
        read_json(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{\n"a": }')
    with pytest.raises(DataError, match=r"bad.json:2"):
        read_json(bad)


def test_written_files_get_umask_permissions(tmp_path):
    target = tmp_path / "card.json"
    write_json(target, {})
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask


def test_read_json_of_bytes_that_are_not_utf8_names_the_file(tmp_path):
    path = tmp_path / "card.json"
    path.write_bytes(b'{"tag": "\xff\xfe"}')
    with pytest.raises(DataError, match="not UTF-8 text") as e:
        read_json(path)
    assert e.value.path == path
