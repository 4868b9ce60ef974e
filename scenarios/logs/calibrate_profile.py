"""The calibration's profile: fitted values written into a twin profile, and that profile written as TOML."""
from __future__ import annotations

import json
from pathlib import Path


def profile_with(profile, params, values, latency_ticks: int | None = None) -> dict:
    """The profile as a dict with the fitted values written in (the payload lives in the scene: :func:`scene_with`)."""
    d = profile.to_dict()
    for p, v in zip(params, values):
        if p.section in ("feedback", "scene"):
            continue
        vec = list(d[p.section][p.key])
        vec[p.index] = float(v)
        d[p.section][p.key] = vec
    if latency_ticks is not None:
        d["feedback"]["latency_ticks"] = int(latency_ticks)
    return d


def scene_with(scene, params, values):
    """The scene (a :class:`twin.scene.SceneDescription`, or None for the lab layout) with a fitted payload
    written in; ``scene`` itself when no payload is fitted."""
    changes = {p.key: float(v) for p, v in zip(params, values) if p.section == "scene"}
    if not changes:
        return scene
    from twin.scene import SceneDescription

    return (scene or SceneDescription()).replace(**changes)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def write_profile(profile: dict, path, header: str = "") -> Path:
    """Write a profile dict as TOML that :func:`twin.profile.load_profile` reads back."""
    path = Path(path)
    lines = [f"# {ln}" for ln in header.splitlines()]
    for k in ("name", "description"):
        if k in profile:
            lines.append(f"{k} = {_toml_value(profile[k])}")
    for sec, vals in profile.items():
        if isinstance(vals, dict):
            lines += ["", f"[{sec}]"] + [f"{k} = {_toml_value(v)}" for k, v in vals.items()]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path
