"""Where a run came from: the commit, the package versions, the command, the machine,
the cache its autoencoders come from.

``record_start`` appends one entry to the run folder's ``provenance.json`` each time a
process starts on it (a fresh run, then each ``--resume``), so a run resumed from
another checkout shows both commits. ``read_provenance`` gives the entries (an empty
list for a run of an earlier release, which recorded none).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from fixrl.pretrain.data import cache_dir
from fixrl.training.run_folder import PROVENANCE

PACKAGES = ("fixrl", "torch", "torchrl", "tensordict", "mujoco", "gpytorch", "numpy")


def git_state(folder: Path) -> dict:
    """The commit of the checkout holding ``folder`` and whether its tracked files
    differ from it; both None outside a git checkout (an installed wheel)."""

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(
                ["git", *args],
                cwd=folder,
                capture_output=True,
                text=True,
                timeout=10,
            )
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def versions() -> dict[str, str | None]:
    """Installed versions of fixrl's main packages (None: not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def cpu_model() -> str:
    """The CPU's model name (Linux), else what ``platform`` says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(argv: list[str] | None = None) -> dict:
    """This process's provenance entry."""
    argv = sys.argv if argv is None else argv
    return {
        "started": datetime.datetime.now(datetime.timezone.utc).isoformat(
            timespec="seconds"
        ),
        "command": shlex.join([Path(sys.executable).name, *argv]),
        **git_state(Path(__file__).resolve().parent),
        "versions": versions(),
        "cpu_count": os.cpu_count(),
        "cpu": cpu_model(),
        "platform": platform.platform(),
        # where the run's autoencoders and floors are read from (and pretrained
        # into): another cache, e.g. of autoencoders of another width, shows here
        "fixrl_cache": str(cache_dir().resolve()),
    }


def read_provenance(run_dir: Path) -> list[dict]:
    """The entries of a run folder's ``provenance.json`` (none: an empty list)."""
    path = Path(run_dir) / PROVENANCE
    return json.loads(path.read_text()) if path.is_file() else []


def record_start(run_dir: Path, argv: list[str] | None = None) -> dict:
    """Append this process's entry to ``run_dir/provenance.json``; returns it."""
    entry = provenance(argv)
    entries = [*read_provenance(run_dir), entry]
    path = Path(run_dir) / PROVENANCE
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(entries, indent=2) + "\n")
    tmp.replace(path)
    return entry


def markdown_lines(runs: dict[str, list[Path]]) -> list[str]:
    """A report's provenance section: one line per run folder."""
    lines = [
        "## Provenance",
        "",
        "Commit (+dirty), torch / torchrl, cores, per run:",
        "",
    ]
    for dirs in runs.values():
        lines += [f"- {d.name}: {summary(read_provenance(d))}" for d in dirs]
    return [*lines, ""]


def summary(entries: list[dict]) -> str:
    """One line for a report: the commits (``+dirty``), torch / torchrl versions."""
    if not entries:
        return "not recorded (the run predates provenance.json)"
    commits = []
    for e in entries:
        commit = (e.get("commit") or "no git")[:10] + (
            "+dirty" if e.get("dirty") else ""
        )
        if commit not in commits:
            commits.append(commit)
    v = entries[-1].get("versions", {})
    return (
        f"{', '.join(commits)}; torch {v.get('torch')}, torchrl {v.get('torchrl')}; "
        f"{entries[-1].get('cpu_count')} cores ({entries[-1].get('cpu')})"
    )
