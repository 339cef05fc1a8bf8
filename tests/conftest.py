"""Shared test setup: headless MuJoCo rendering before anything imports mujoco."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import importlib.util  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def load_script(folder: str, name: str):
    """A script (``<folder>/<name>.py``, e.g. a recipe or a study) as a module,
    loaded from its file the way ``python <folder>/<name>.py`` runs it, without
    touching ``sys.path``; loaded once per test session."""
    module_name = f"fixrl_{folder}_{name}"
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(
        module_name, ROOT / folder / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


def load_recipe(name: str):
    """A recipe script (``recipes/<name>.py``) as a module (``load_script``)."""
    return load_script("recipes", name)


def load_study(name: str):
    """A study script (``studies/<name>.py``) as a module (``load_script``)."""
    return load_script("studies", name)
