"""wpt.io.cache under damage: an entry that cannot be read (zero bytes, truncated, garbage, a
directory) or holds other arrays than it should is removed and rebuilt, the next load reads the
rebuilt entry; a write reaches the disk (fsync) before its rename."""

import os
import zipfile

import numpy as np
import pytest

from wpt.io import cache as _cache


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("WPT_CACHE_DIR", str(tmp_path))
    return tmp_path


def _load(calls, keys=None):
    def build():
        calls.append(1)
        return {"a": np.arange(1000, dtype=np.float64), "b": np.array([len(calls)], np.int32)}

    return _cache.load_or_build("kind", "d", build, keys=keys)


def _good_bytes(cache) -> bytes:
    _load([])
    data = (cache / "kind" / "d.npz").read_bytes()
    (cache / "kind" / "d.npz").unlink()
    return data


def _wrong_keys(path):
    np.savez(path, c=np.zeros(3))  # a valid .npz, but not an entry of this kind


def _listed_but_missing(path):
    np.savez(path, a=np.zeros(3), **{_cache.KEYS_ENTRY: np.array(["a", "b"])})


DAMAGE = {
    "zero bytes": lambda path, good: path.write_bytes(b""),
    "truncated": lambda path, good: path.write_bytes(good[: len(good) // 2]),
    "truncated member": lambda path, good: path.write_bytes(good[:-200]),
    "garbage": lambda path, good: path.write_bytes(b"\x00\xffnot an npz" * 100),
    "zip of garbage": lambda path, good: zipfile.ZipFile(path, "w").writestr("a.npy", b"junk"),
    "pickled object array": lambda path, good: np.savez(path, a=np.array([{}], dtype=object)),
    "wrong keys": lambda path, good: _wrong_keys(path),
    "listed keys missing": lambda path, good: _listed_but_missing(path),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_entry_is_removed_and_rebuilt(cache, damage):
    good = _good_bytes(cache)
    path = cache / "kind" / "d.npz"
    DAMAGE[damage](path, good)
    calls = []
    arrays = _load(calls)
    assert calls == [1]  # rebuilt, no exception
    assert sorted(arrays) == ["a", "b"]
    np.testing.assert_array_equal(arrays["a"], np.arange(1000))
    again = _load(calls)
    assert calls == [1]  # the second load reads the rebuilt entry
    assert sorted(again) == ["a", "b"] and again["b"][0] == 1
    with np.load(path) as z:  # the file on disk is a whole entry again
        assert sorted(z.files) == sorted(["a", "b", _cache.KEYS_ENTRY])


def test_a_directory_in_place_of_an_entry_only_costs_a_rebuild(cache):
    (cache / "kind" / "d.npz").mkdir(parents=True)
    calls = []
    assert sorted(_load(calls)) == ["a", "b"] and calls == [1]
    assert sorted(_load(calls)) == ["a", "b"] and calls == [1, 1]  # cannot be stored: built each time


def test_an_entry_without_the_keys_the_caller_expects_is_rebuilt(cache):
    calls = []
    _load(calls)
    assert calls == [1]
    _load(calls, keys=("a", "b"))
    assert calls == [1]
    arrays = _load(calls, keys=("a", "b", "c"))  # the caller now expects another array
    assert calls == [1, 1] and sorted(arrays) == ["a", "b"]


def test_a_write_is_fsynced_before_its_rename(cache, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}") if os.path.exists("/proc/self/fd") else fd))
        return real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", str(src)))
        return real_replace(src, dst)

    monkeypatch.setattr(_cache.os, "fsync", fsync)
    monkeypatch.setattr(_cache.os, "replace", replace)
    _load([])
    kinds = [e[0] for e in events]
    assert kinds == ["fsync", "replace"]
    if isinstance(events[0][1], str):
        assert events[0][1] == events[1][1]  # the temporary file itself was synced
    assert not [p for p in (cache / "kind").iterdir() if p.name.startswith(".")]


def test_a_failed_write_leaves_no_temporary_file(cache, monkeypatch):
    def fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(_cache.os, "fsync", fsync)
    calls = []
    assert sorted(_load(calls)) == ["a", "b"]
    assert list((cache / "kind").iterdir()) == []
