"""Run files (CSVs, JSON summaries, checkpoints) are written atomically and readable like any
file the user writes: the umask decides their mode, not the temporary file's 0o600."""

import os
import sys

import pytest

from torchrl_coin.results import atomic_write, write_episode_csv, write_json

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX file modes")


@pytest.fixture
def umask():
    """Sets the process's umask for one test and restores it after."""
    old = os.umask(0o022)
    yield lambda mask: os.umask(mask)
    os.umask(old)


def mode(path):
    return path.stat().st_mode & 0o777


def test_run_files_follow_the_umask(tmp_path, umask):
    umask(0o022)
    csv_path = write_episode_csv(tmp_path / "run.csv", [10, 20], [1.0, 2.0])
    json_path = write_json(tmp_path / "summary.json", {"iterations": 2})
    binary = atomic_write(tmp_path / "ckpt.pt", lambda fh: fh.write(b"\0\1"), binary=True)
    assert [mode(p) for p in (csv_path, json_path, binary)] == [0o644] * 3
    umask(0o077)  # a user who keeps files private still gets private files
    assert mode(write_json(tmp_path / "private.json", {})) == 0o600
    umask(0o002)
    assert mode(write_json(tmp_path / "group.json", {})) == 0o664
    assert csv_path.read_text().splitlines() == ["env_step,episode_return", "10,1.0", "20,2.0"]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # no leftovers


def test_rewrite_replaces_the_file_and_keeps_the_umask_mode(tmp_path, umask):
    umask(0o022)
    path = write_json(tmp_path / "summary.json", {"a": 1})
    os.chmod(path, 0o600)
    write_json(path, {"a": 2})
    assert mode(path) == 0o644
    assert path.read_text() == '{\n  "a": 2\n}\n'


def test_failed_write_leaves_no_file(tmp_path, umask):
    def boom(fh):
        fh.write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(tmp_path / "run.csv", boom)
    assert list(tmp_path.iterdir()) == []
