"""The `cup=` argument's names resolve to cup folders; family mugs are generated once, the same."""

from __future__ import annotations

import json

import pytest

from ms_rcgrasp.objects.catalog import cache_dir, resolve_cups
from ms_rcgrasp.objects.cup import load_cup_spec
from ms_rcgrasp.objects.mug_family import family, write_mug
from ms_rcgrasp.paths import CUP_DIR


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MS_RCGRASP_CACHE", str(tmp_path / "cache"))
    return cache_dir()


def test_default_is_todays_cup_and_generates_nothing(cache):
    assert resolve_cups("default") == (CUP_DIR,)
    assert load_cup_spec().name == "default" and load_cup_spec() is load_cup_spec(CUP_DIR)
    assert not cache.exists()


def test_a_split_is_its_family_generated_once_under_the_cache(cache, tmp_path):
    folders = resolve_cups("test")
    assert [f.name for f in folders] == [p.name for p in family("test")] and len(set(folders)) == 16
    assert all(f.parent == cache / "test" for f in folders)
    first = folders[0]
    written = write_mug(family("test")[0], tmp_path / "fresh")
    assert json.loads((first / "cup.json").read_text()) == written, "the cached mug is the family's mug"
    stamp = (first / "cup.json").stat().st_mtime_ns
    assert resolve_cups("test") == folders and (first / "cup.json").stat().st_mtime_ns == stamp  # not rewritten
    assert not [p for p in (cache / "test").iterdir() if p.name.startswith(".")], "no scratch folder left"


def test_a_name_or_a_folder_is_one_cup(cache, tmp_path):
    mug = family("train")[3]
    (folder,) = resolve_cups(mug.name)
    assert folder == cache / "train" / mug.name and load_cup_spec(folder).name == mug.name
    own = tmp_path / "my_cup"
    write_mug(mug, own)
    assert resolve_cups(str(own)) == (own.resolve(),)


def test_what_is_no_cup_is_named(cache, tmp_path):
    with pytest.raises(ValueError, match="'mug-00000000' is neither"):
        resolve_cups("mug-00000000")
    with pytest.raises(ValueError, match="neither 'default', 'train', 'test'"):
        resolve_cups(str(tmp_path))
    with pytest.raises(ValueError, match="cup must be"):
        resolve_cups(3)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "cup.json").write_text('{"mass": 0.3}')
    with pytest.raises(ValueError, match="broken is not a cup folder.*KeyError"):
        load_cup_spec(broken)
