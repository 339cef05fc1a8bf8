"""The built wheel ships the assets (scene, object sets) and finds them installed.

Runs in the default suite, hence in CI (``.ci/run``); it needs ``hatchling`` in the
environment because the build runs without isolation (no network needed).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ASSETS = (
    "fixrl/_assets/stereo_head.xml",
    "fixrl/_assets/objects/train.json",
    "fixrl/_assets/objects/test.json",
    "fixrl/_assets/objects/eval.json",
)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """Build the wheel of this checkout into a temporary folder."""
    if importlib.util.find_spec("hatchling") is None:
        pytest.fail(
            "hatchling is missing: install the test extra, pip install -e '.[test]'"
        )
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--quiet",
            "--wheel-dir",
            str(out),
            str(REPO),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    (path,) = out.glob("fixrl-*.whl")
    return path


def test_wheel_contains_assets(wheel):
    """The scene file and both object sets are inside the wheel as fixrl/_assets."""
    names = set(zipfile.ZipFile(wheel).namelist())
    assert set(ASSETS) <= names
    assert "fixrl/assets.py" in names and "fixrl/envs/gym_env.py" in names


def test_installed_wheel_finds_assets(wheel, tmp_path):
    """Unpacked alone (no checkout on sys.path), fixrl.assets finds its files."""
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = (
        "import json; import fixrl.assets as a;"
        " p = a.asset_path('objects/test.json');"
        " print(json.dumps([str(a.assets_dir()), len(json.loads(p.read_text())"
        "['objects'])]))"
    )
    # -S: no site-packages (so no editable install of the checkout); the unpacked
    # wheel is the working directory, the first entry of sys.path for -c
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run(
        [sys.executable, "-S", "-c", code],
        cwd=site,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    found, n_objects = json.loads(run.stdout)
    assert Path(found) == site / "fixrl" / "_assets"
    assert n_objects >= 4
