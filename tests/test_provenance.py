"""A run records where it came from: commit, tree state, versions, command, cores."""

import os
import subprocess

import torch

from fixrl.training import provenance
from fixrl.training.provenance import git_state, read_provenance, record_start


def test_each_start_appends_an_entry_with_the_checkout_and_versions(
    tmp_path, monkeypatch
):
    """Two starts give two entries; the commit is this checkout's HEAD, the versions
    and the core count are this process's, the command line is the one given, and
    the cache the autoencoders come from is ``$FIXRL_CACHE``."""
    monkeypatch.setenv("FIXRL_CACHE", str(tmp_path / "cache"))
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"],
        cwd=os.path.dirname(provenance.__file__),
        capture_output=True,
        text=True,
    ).stdout.strip()
    record_start(tmp_path, ["recipes/ddpg_filtered.py", "--seed", "1"])
    entry = record_start(tmp_path, ["recipes/ddpg_filtered.py", "--resume"])
    entries = read_provenance(tmp_path)
    assert len(entries) == 2 and entries[1] == entry
    assert entry["commit"] == (head or None)
    assert isinstance(entry["dirty"], bool) or entry["commit"] is None
    assert entry["versions"]["torch"].split("+")[0] == torch.__version__.split("+")[0]
    assert entry["cpu_count"] == os.cpu_count()
    assert entries[0]["command"].endswith("recipes/ddpg_filtered.py --seed 1")
    assert provenance.summary(entries).startswith((head or "no git")[:10])
    assert entry["fixrl_cache"] == str((tmp_path / "cache").resolve())


def test_outside_a_checkout_commit_and_tree_state_are_unknown(tmp_path):
    """A folder outside git (an installed wheel) records None, not a guess."""
    assert git_state(tmp_path) == {"commit": None, "dirty": None}


def test_a_run_without_provenance_says_so(tmp_path):
    """A run folder of an earlier release has no entries, and the report says so."""
    assert read_provenance(tmp_path) == []
    assert "not recorded" in provenance.summary([])
