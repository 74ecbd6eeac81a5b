"""Which cup an env grasps: the `cup=` argument of every `RCGrasp-*` env, resolved to cup folders.

    "default"        today's cup (assets/objects/cup/): every result before the mug family
    "train", "test"  the mug family's fixed splits (64 and 16 shapes, `mug_family.family`)
    NAME             one family mug by its name (e.g. "mug-a49c0ad7")
    PATH             a folder holding cup.json and the meshes (a generated mug, `rcgrasp object import`)

The family's folders are generated on first use under the cache (`MS_RCGRASP_CACHE`, default
~/.cache/ms_rcgrasp/mugs/<split>/<name>): a mug's name is the hash of its parameters, so a folder
of that name always holds the same mug, and generation is deterministic.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from functools import lru_cache
from pathlib import Path

from ..paths import CUP_DIR
from .mug_family import FAMILY_SIZES, MugParameters, family, split_of, write_mug

SETS = ("default", *FAMILY_SIZES)


def cache_dir() -> Path:
    return Path(os.environ.get("MS_RCGRASP_CACHE", Path.home() / ".cache" / "ms_rcgrasp")) / "mugs"


def resolve_cups(cup: str | os.PathLike) -> tuple[Path, ...]:
    """The cup folders `cup` names (one, or a split's), generating family mugs not yet cached."""
    if not isinstance(cup, (str, os.PathLike)):
        raise ValueError(f"cup must be 'default', 'train', 'test', a family mug's name or a folder, got {cup!r}")
    text = os.fspath(cup)
    if text == "default":
        return (CUP_DIR,)
    if text in FAMILY_SIZES:
        return tuple(_materialized(params) for params in family(text))
    mug = _family_member(text)
    if mug is not None:
        return (_materialized(mug),)
    folder = Path(text).expanduser()
    if (folder / "cup.json").is_file():
        return (folder.resolve(),)
    raise ValueError(f"cup {text!r} is neither 'default', 'train', 'test', a family mug's name "
                     f"(`mug_family.family`) nor a folder with a cup.json")


def is_catalog_name(name: str) -> bool:
    """Whether `name` is one cup of the catalog by name ("default" or a family mug's), not a path."""
    return name == "default" or _family_member(name) is not None


@lru_cache(maxsize=1)
def _members() -> dict[str, MugParameters]:
    return {params.name: params for split in FAMILY_SIZES for params in family(split)}


def _family_member(name: str) -> MugParameters | None:
    return _members().get(name) if name.startswith("mug-") else None


def _materialized(params: MugParameters) -> Path:
    """The mug's cached folder, written atomically (parallel workers may build it at once)."""
    folder = cache_dir() / split_of(params) / params.name
    if (folder / "cup.json").is_file():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{params.name}-", dir=folder.parent))
    try:
        write_mug(params, scratch)
        os.replace(scratch, folder)
    except OSError:
        if not (folder / "cup.json").is_file():  # a rename onto a folder another process just wrote fails
            raise
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return folder
