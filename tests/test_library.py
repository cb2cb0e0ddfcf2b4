"""CMP library on disk: names validated, atomic writes, a writer killed mid-save loses nothing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from app.store.atomic import atomic_write, stray_temporaries
from app.store.library import FORMAT_VERSION, Library, LibraryError, NotInLibrary, check_name, default_folder

ROOT = Path(__file__).resolve().parent.parent


def cmp_like(version: int, size: int = 10) -> dict:
    """A stand-in for an exported CMP whose every weight says which version wrote it."""
    return {"target": 0, "version_marker": version, "tp": {"w": [[float(version)] * 3] * size}}


@pytest.mark.parametrize("name", ["a", "reach-1", "Paper_v2.3", "x" * 64, "0"])
def test_valid_names_are_accepted(name):
    """Letters, digits, '_', '-', '.' up to 64 characters are valid names."""
    assert check_name(name) == name


@pytest.mark.parametrize(
    "name", ["", "../etc/passwd", "..", "a/b", "a\\b", ".hidden", "-x", "x" * 65, "a..b", "név", "a b", "a\x00b"]
)
def test_path_traversal_and_odd_names_are_refused(name, tmp_path):
    """Traversal, separators, hidden files, too long or non-ASCII names raise LibraryError naming the rule."""
    with pytest.raises(LibraryError, match="letters, digits"):
        Library(tmp_path).save(name, cmp_like(1))
    assert list(tmp_path.iterdir()) == []


def test_save_list_load_delete_round_trip(tmp_path):
    """A saved CMP is listed, loads back equal, and is gone after delete."""
    lib = Library(tmp_path / "lib")
    assert lib.list() == []
    lib.save("one", cmp_like(1))
    lib.save("two", cmp_like(2))
    assert [e.name for e in lib.list()] == ["one", "two"]
    assert lib.load("two") == cmp_like(2)
    lib.save("two", cmp_like(3))
    assert lib.load("two") == cmp_like(3)
    lib.delete("one")
    assert [e.name for e in lib.list()] == ["two"]
    with pytest.raises(NotInLibrary):
        lib.load("one")
    with pytest.raises(NotInLibrary):
        lib.delete("one")


def test_files_of_another_version_or_not_json_are_refused(tmp_path):
    """A file with another format version, or not JSON, raises LibraryError saying why."""
    lib = Library(tmp_path)
    (tmp_path / "old.json").write_text('{"format": "cmp-lab/cmp", "format_version": 0, "cmp": {}}')
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(LibraryError, match=f"this lab reads version {FORMAT_VERSION}"):
        lib.load("old")
    with pytest.raises(LibraryError, match="not valid JSON"):
        lib.load("junk")


def test_default_folder_follows_xdg_data_home(monkeypatch, tmp_path):
    """The default library is $XDG_DATA_HOME/cmp-lab/library, else ~/.local/share/cmp-lab/library."""
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert default_folder() == tmp_path / "cmp-lab" / "library"
    monkeypatch.delenv("XDG_DATA_HOME")
    assert default_folder() == Path.home() / ".local" / "share" / "cmp-lab" / "library"


def test_failed_write_keeps_the_previous_version(tmp_path):
    """An exception between the write and the rename leaves the old file and no temporary."""
    lib = Library(tmp_path)
    lib.save("keep", cmp_like(1))

    def crash(tmp: Path) -> None:
        raise OSError("disk pulled out")

    with pytest.raises(OSError):
        lib.save("keep", cmp_like(2), before_replace=crash)
    assert lib.load("keep") == cmp_like(1) and stray_temporaries(tmp_path) == []


WRITER = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {root!r})
    from app.store.library import Library
    lib = Library({folder!r})
    mode = sys.argv[1]
    def big(v):
        return {{"target": 0, "version_marker": v, "tp": {{"w": [[float(v)] * 3] * 40000}}}}
    if mode == "pause-before-rename":
        def hold(tmp):
            print("READY", tmp, flush=True)
            time.sleep(60)
        lib.save("work", big(2), before_replace=hold)
    else:
        v = 2
        while True:
            lib.save("work", big(v))
            print("SAVED", v, flush=True)
            v += 1
    """
)


def start_writer(tmp_path: Path, mode: str) -> subprocess.Popen:
    script = tmp_path / "writer.py"
    script.write_text(WRITER.format(root=str(ROOT), folder=str(tmp_path / "lib")))
    return subprocess.Popen([sys.executable, str(script), mode], stdout=subprocess.PIPE, text=True)


def test_writer_killed_between_write_and_rename_leaves_the_previous_version(tmp_path):
    """SIGKILL after the new version is written and synced but before the rename: the old one loads intact."""
    lib = Library(tmp_path / "lib")
    lib.save("work", {"target": 0, "version_marker": 1, "tp": {"w": [[1.0] * 3] * 40000}})
    proc = start_writer(tmp_path, "pause-before-rename")
    try:
        line = proc.stdout.readline()  # blocks until the child wrote its temporary file (or died)
        assert line.startswith("READY"), line
        tmp = Path(line.split()[1])
        assert tmp.exists() and tmp.stat().st_size > 500_000  # the new ~0.7 MB version is on disk
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    assert proc.returncode == -signal.SIGKILL
    saved = lib.load("work")
    assert saved["version_marker"] == 1 and len(saved["tp"]["w"]) == 40000
    assert [e.name for e in lib.list()] == ["work"]  # the stray temporary is not listed
    assert stray_temporaries(tmp_path / "lib") == [tmp]


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.05, 0.2, 0.45])
def test_writer_killed_at_a_random_moment_of_repeated_saves_leaves_a_whole_version(tmp_path, delay):
    """SIGKILL at some point of a loop of ~0.7 MB saves: the file is always one complete version."""
    lib = Library(tmp_path / "lib")
    lib.save("work", {"target": 0, "version_marker": 1, "tp": {"w": [[1.0] * 3] * 40000}})
    proc = start_writer(tmp_path, "loop")
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:  # first save done: the loop runs
            if proc.stdout.readline().startswith("SAVED"):
                break
        time.sleep(delay)  # then kill at an arbitrary point of a later save
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    saved = lib.load("work")
    v = saved["version_marker"]
    assert v >= 1 and saved["tp"]["w"] == [[float(v)] * 3] * 40000


def test_atomic_write_replaces_whole_files(tmp_path):
    """atomic_write creates missing folders and replaces the content in one step."""
    p = tmp_path / "a" / "b.txt"
    atomic_write(p, b"one")
    atomic_write(p, b"two")
    assert p.read_bytes() == b"two" and stray_temporaries(p.parent) == []
