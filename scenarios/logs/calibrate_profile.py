"""The calibration's profile: fitted values written into a twin profile, and that profile written as TOML."""
from __future__ import annotations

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


def write_profile(profile: dict, path, header: str = "") -> Path:
    """Write a profile dict as TOML that :func:`twin.profile.load_profile` reads back: ``header`` as comment
    lines, then the profile by :mod:`tomli_w` (a field that is None, "not set", is left out: TOML has no null).
    """
    import tomli_w

    def present(d):
        return {k: present(v) if isinstance(v, dict) else v for k, v in d.items() if v is not None}

    path = Path(path)
    text = "".join(f"# {ln}\n" for ln in header.splitlines()) + tomli_w.dumps(present(profile))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path
