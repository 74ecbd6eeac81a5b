"""Config files that extend another: a preset says only how it differs from the one it builds on.

`{"extends": "quick", "whole": {"env_steps": 245760}}` is the `quick` preset with a longer whole
stage. Objects merge key by key, the `tasks` list merges by each entry's `task` number, and any
other value (a list included) replaces the base's. The result is a plain config dict: a run's
`config.json` holds it resolved, so it reads the same whatever its base becomes later.
"""

from __future__ import annotations

from pathlib import Path

from ms_rcgrasp.config_dicts import read_json_object

PRESETS = Path(__file__).resolve().parent / "presets"


def preset_path(name: str) -> Path:
    """The file of the shipped preset `name`."""
    return PRESETS / f"{name}.json"


def read_config_file(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict:
    """The config dict in `path` with its `extends` chain resolved. `extends` names a preset
    (`quick`) or a JSON file, relative to the extending file; a loop is an error naming it. A
    file that names no `preset` of its own is labelled its base's plus its name (`quick+mine`
    for `mine.json`), so the runs it makes and their reports never pass for the base's."""
    path = Path(path).resolve()
    if path in _chain:
        raise ValueError(f"config files extend each other in a loop: {' -> '.join(p.name for p in (*_chain, path))}")
    data = read_json_object(path, "config file")
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base:
        raise ValueError(f"{path}: extends names a preset or a JSON file, got {base!r}")
    base_path = path.parent / base if base.endswith(".json") else preset_path(base)
    if not base_path.is_file():
        raise ValueError(f"{path}: extends {base!r}, which is neither a preset nor a file ({base_path})")
    resolved = merged(read_config_file(base_path, (*_chain, path)), data)
    if "preset" not in data and "preset" in resolved:
        resolved["preset"] = f"{resolved['preset']}+{path.stem}"
    return resolved


def merged(base: dict, override: dict) -> dict:
    """`base` with `override` laid over it (the rules in the module's docstring)."""
    out = dict(base)
    for key, value in override.items():
        if key == "tasks" and isinstance(value, list) and isinstance(base.get(key), list):
            out[key] = _merged_tasks(base[key], value)
        elif isinstance(value, dict) and isinstance(base.get(key), dict):
            out[key] = merged(base[key], value)
        else:
            out[key] = value
    return out


def _merged_tasks(base: list, override: list) -> list:
    if not all(isinstance(t, dict) and "task" in t for t in (*base, *override)):
        raise ValueError("every entry of tasks needs its task number to extend a config: {\"task\": 1, ...}")
    plans = {t["task"]: t for t in base}
    for plan in override:
        plans[plan["task"]] = merged(plans.get(plan["task"], {}), plan)
    return list(plans.values())
