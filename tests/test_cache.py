"""wpt.io.cache: entries round-trip, a broken entry is rebuilt, and each kind stays within its byte
budget by dropping the least recently used entries (a load counts as a use); temporary files
of failed or killed writes do not stay."""

import os

import numpy as np
import pytest

from wpt.errors import WptError
from wpt.io import cache as _cache


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("WPT_CACHE_DIR", str(tmp_path))
    return tmp_path


def _store(digest, n, calls):
    def build():
        calls.append(digest)
        return {"a": np.full(n, len(calls), np.float64)}

    return _cache.load_or_build("kind", digest, build)


def _age(cache, digest, seconds_ago):
    t = os.path.getmtime(cache / "kind" / f"{digest}.npz") - seconds_ago
    os.utime(cache / "kind" / f"{digest}.npz", (t, t))


def test_entries_round_trip_and_broken_ones_are_rebuilt(cache):
    calls = []
    first = _store("x", 10, calls)
    again = _store("x", 10, calls)
    assert calls == ["x"]  # the second call loaded the stored entry
    np.testing.assert_array_equal(first["a"], again["a"])
    (cache / "kind" / "x.npz").write_bytes(b"not an npz")
    rebuilt = _store("x", 10, calls)
    assert calls == ["x", "x"] and rebuilt["a"][0] == 2


def test_the_least_recently_used_entries_go_beyond_the_budget(cache, monkeypatch):
    calls = []
    n = 10_000  # 80 kB of float64 per entry
    size = None
    for i, d in enumerate("abc"):
        _store(d, n, calls)
        _age(cache, d, 300 - 100 * i)  # a oldest, then b, then c
        size = os.path.getsize(cache / "kind" / f"{d}.npz")
    monkeypatch.setattr(_cache, "MAX_BYTES", int(3.5 * size))
    _store("a", n, calls)  # a load: a is now the most recently used
    assert calls == ["a", "b", "c"]
    _store("d", n, calls)  # four entries > 3.5: the least recently used one (b) goes
    left = sorted(p.stem for p in (cache / "kind").glob("*.npz"))
    assert left == ["a", "c", "d"]
    monkeypatch.setattr(_cache, "MAX_BYTES", size // 2)
    _store("e", n, calls)  # alone above the budget: everything else goes, the new entry stays
    assert sorted(p.stem for p in (cache / "kind").glob("*.npz")) == ["e"]


def test_prune_leaves_entries_being_written_alone(cache):
    folder = cache / "kind"
    folder.mkdir()
    (folder / ".y.123.tmp.npz").write_bytes(b"x" * 1000)
    (folder / "z.npz").write_bytes(b"x" * 1000)
    _cache.prune(folder, limit=0)
    assert [p.name for p in folder.iterdir()] == [".y.123.tmp.npz"]


def test_a_killed_writers_temporary_file_goes_once_it_is_stale(cache):
    folder = cache / "kind"
    folder.mkdir()
    for name, age in ((".old.1.tmp.npz", _cache.STALE_TMP_S + 60), (".new.2.tmp.npz", 60)):
        (folder / name).write_bytes(b"x" * 1000)
        t = os.path.getmtime(folder / name) - age
        os.utime(folder / name, (t, t))
    _store("z", 10, [])  # a store prunes the kind
    assert sorted(p.name for p in folder.iterdir()) == [".new.2.tmp.npz", "z.npz"]


def test_a_failed_write_leaves_no_temporary_file(cache, monkeypatch):
    def fail(*a):
        raise OSError("disk full")

    monkeypatch.setattr(_cache.os, "replace", fail)
    calls = []
    assert _store("x", 10, calls)["a"][0] == 1  # the built arrays all the same
    assert list((cache / "kind").iterdir()) == []


@pytest.mark.parametrize("raw", ["lots", "-1", "nan", "inf"])
def test_a_bad_budget_is_one_clear_error(cache, monkeypatch, raw):
    _store("x", 10, [])
    monkeypatch.setenv("WPT_CACHE_MAX_MB", raw)
    for digest in ("x", "y"):  # a load as well as a store
        with pytest.raises(WptError, match="WPT_CACHE_MAX_MB must be a number of megabytes >= 0, got"):
            _store(digest, 10, [])


def test_the_budget_comes_from_the_environment(monkeypatch):
    monkeypatch.setenv("WPT_CACHE_MAX_MB", "1.5")
    assert _cache.max_bytes() == 3 * 2**19
    monkeypatch.delenv("WPT_CACHE_MAX_MB")
    assert _cache.max_bytes() == 512 * 2**20
