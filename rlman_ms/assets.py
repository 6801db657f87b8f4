"""Locates the project's assets: assets/ beside the package in a source checkout or
editable install, rlman_ms/_assets inside an installed wheel."""
from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent
_CANDIDATES = (_HERE / "_assets", _HERE.parent / "assets")


def asset_dir(must_exist: bool = True) -> Path:
    for cand in _CANDIDATES:
        if (cand / "urdf").is_dir():
            return cand
    if must_exist:
        raise FileNotFoundError(
            "rlman_ms assets not found; looked in " + ", ".join(str(c) for c in _CANDIDATES)
            + ". Reinstall the package (pip install .) or run from a source checkout."
        )
    return _CANDIDATES[1]


def urdf_path(name: str) -> Path:
    path = asset_dir() / "urdf" / name
    if not path.is_file():
        raise FileNotFoundError(f"URDF {name!r} missing from {path.parent}; run python -m rlman_ms.assets_gen")
    return path
