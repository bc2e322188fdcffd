"""Atomic writes: all or nothing, and the permissions of an ordinary new file."""

import os
import stat

import pytest

from flexarm.io.files import atomic_path, write_json, write_text


def test_written_file_has_umask_permissions_and_no_temporary_left(tmp_path):
    old = os.umask(0o022)
    os.umask(old)
    target = tmp_path / "out" / "report.md"
    write_text(target, "hello\n")
    assert target.read_text() == "hello\n"
    # the temporary file of mkstemp is 0600; the result must be readable like any output
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~old
    assert [p.name for p in target.parent.iterdir()] == ["report.md"]


def test_failed_write_keeps_the_previous_file(tmp_path):
    target = tmp_path / "metrics.json"
    write_json(target, {"a": 1})
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        with open(tmp, "w") as fh:
            fh.write("{half")
        raise RuntimeError("interrupted")
    assert target.read_text() == '{\n  "a": 1\n}\n'
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]
