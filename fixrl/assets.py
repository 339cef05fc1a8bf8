"""Locate the files of the top-level ``assets/`` folder, in a checkout or a wheel."""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
# A wheel ships assets/ as fixrl/_assets (pyproject force-include); a checkout or an
# editable install reads the repository's top-level assets/ folder.
_CANDIDATES = (_PACKAGE_DIR / "_assets", _PACKAGE_DIR.parent / "assets")


def assets_dir() -> Path:
    """The folder holding the MJCF scene and the object sets."""
    for candidate in _CANDIDATES:
        if (candidate / "stereo_head.xml").is_file():
            return candidate
    raise FileNotFoundError(
        f"fixrl assets not found in any of {[str(c) for c in _CANDIDATES]}; "
        "reinstall fixrl (`pip install .`) from a complete checkout"
    )


def asset_path(name: str) -> Path:
    """Path of one asset, e.g. ``asset_path("objects/train.json")``."""
    path = assets_dir() / name
    if not path.exists():
        raise FileNotFoundError(f"no asset {name!r} in {assets_dir()}")
    return path
