"""Checkpoints and policy files load without running code from them; a shared
policy file evaluates like its run; a network never loads another's weights."""

import json
import os
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import load_recipe

from fixrl.config.learner import learner_config, parse_learner_args
from fixrl.ddpg.agent import Agent
from fixrl.training import convert_checkpoint
from fixrl.training.checkpoint import (
    MANIFEST,
    STATE,
    CheckpointError,
    UnsafeCheckpoint,
    checksums,
    load_checkpoint,
    load_state,
    numpy_rng_state,
)
from fixrl.training.policy_file import load_policy, policy_settings_of

ddpg_filtered = load_recipe("ddpg_filtered")
NETWORK = {"batch_norm": "all", "shared_trunk": False}  # not the defaults


def tiny(run_dir: Path, **overrides):
    options = {"run_dir": str(run_dir), "progress": False, "wandb": False}
    options.update(video_episodes=0, eval_episodes=3, reward="supervised")
    return learner_config("tiny", **{**options, **overrides})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny run with BatchNorm everywhere and two trunks, its policy exported."""
    mp = pytest.MonkeyPatch()
    mp.setenv("FIXRL_CACHE", str(tmp_path_factory.mktemp("fixrl_cache")))
    folder = tmp_path_factory.mktemp("runs") / "bn"
    ddpg_filtered.main(tiny(folder, export_policy=str(folder / "policy.pt"), **NETWORK))
    yield folder
    mp.undo()


class Payload:
    """Unpickling it creates a folder: the trace of code run from a file."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return os.mkdir, (self.marker,)


def _tampered(run: Path, tmp_path: Path, file: str, payload) -> Path:
    """A copy of the run whose ``file`` holds ``payload``, with a manifest whose
    checksums match (anyone who writes the file can write the manifest)."""
    copy = tmp_path / "tampered"
    shutil.copytree(run, copy)
    target = copy / "checkpoint" / file
    if target.suffix == ".pkl":  # TorchRL's pickle.load side file
        target.write_bytes(pickle.dumps(payload))
    else:
        torch.save(payload, target)
    manifest = json.loads((copy / "checkpoint" / MANIFEST).read_text())
    manifest["files"] = checksums(copy / "checkpoint")
    (copy / "checkpoint" / MANIFEST).write_text(json.dumps(manifest))
    return copy


def test_state_holds_only_tensors_and_plain_values(run):
    """A run's state loads with ``torch.load(weights_only=True)``, NumPy's RNG
    state included (as a tensor and plain values)."""
    state = torch.load(run / "checkpoint" / STATE, weights_only=True)
    assert isinstance(state["rng"]["numpy"]["state"]["key"], torch.Tensor)
    assert state["step"] == 350


@pytest.mark.parametrize("file", [STATE, "buffer/prefetch.pkl", "buffer/transform.t"])
def test_a_crafted_checkpoint_is_refused_and_runs_nothing(run, tmp_path, file):
    """A pickle that would create a file is refused by load_checkpoint, --resume
    and --eval-only, and the file is never created."""
    marker = tmp_path / "payload_ran"
    copy = _tampered(run, tmp_path, file, {"step": 350, "x": Payload(marker)})
    cfg = tiny(copy, resume=True, **NETWORK)
    with pytest.raises(UnsafeCheckpoint, match="refused"):
        load_checkpoint(copy / "checkpoint", buffer=None if file == STATE else _rb(cfg))
    with pytest.raises(UnsafeCheckpoint):
        ddpg_filtered.main(cfg)
    if file == STATE:  # --eval-only reads state.pt only
        checkpoint = str(copy / "checkpoint")
        evaluation = tiny(tmp_path / "eval", eval_only=True, checkpoint=checkpoint)
        with pytest.raises(UnsafeCheckpoint):
            ddpg_filtered.main(evaluation)
    assert not marker.exists()


def _rb(cfg):
    from fixrl.ddpg.replay import make_filtered_buffer

    return make_filtered_buffer(cfg.buffer_size, cfg.batch_size)


def test_a_crafted_policy_file_is_refused(run, tmp_path):
    """--eval-only on a policy file whose pickle would run code refuses it."""
    marker, policy = tmp_path / "payload_ran", tmp_path / "policy.pt"
    payload = torch.load(run / "policy.pt", weights_only=True)
    payload["actor"] = Payload(marker)
    torch.save(payload, policy)
    cfg = tiny(tmp_path / "eval", eval_only=True, checkpoint=str(policy))
    with pytest.raises(UnsafeCheckpoint, match="weights_only"):
        ddpg_filtered.main(cfg)
    assert not marker.exists()


def test_the_policy_file_holds_the_actor_and_its_settings_only(run):
    """The exported file: format, settings and actor weights; no critic, optimizer,
    buffer or RNG state; a few hundred KiB."""
    payload = torch.load(run / "policy.pt", weights_only=True)
    assert set(payload) == {"format", "version", "settings", "actor"}
    assert payload["settings"]["batch_norm"] == "all"
    assert all(k.split(".")[0] in ("trunk", "head", "invert") for k in payload["actor"])
    assert (run / "policy.pt").stat().st_size < 1 << 20
    assert policy_settings_of(run / "checkpoint") == payload["settings"]


def test_exported_policy_evaluates_like_the_checkpoint_with_default_options(
    run, tmp_path
):
    """--eval-only with the default network options, on the checkpoint folder and on
    the exported file: both read BatchNorm/two trunks from the policy and give the
    same greedy errors, episode by episode."""
    errors = {}
    for name, source in (
        ("checkpoint", run / "checkpoint"),
        ("file", run / "policy.pt"),
    ):
        argv = ["--preset", "tiny", "--eval-only", "--checkpoint", str(source)]
        argv += ["--run-dir", str(tmp_path / name), "--progress", "false"]
        argv += [
            "--eval-episodes",
            "3",
            "--video-episodes",
            "0",
            "--reward",
            "supervised",
        ]
        cfg = parse_learner_args(argv)
        assert cfg.batch_norm == "none"  # the command line's default
        ddpg_filtered.main(cfg)
        out = tmp_path / name / "evaluation"
        errors[name] = [
            (out / f"errors_{s}.csv").read_text() for s in ("train", "test")
        ]
    assert errors["checkpoint"] == errors["file"]


def test_load_policy_refuses_another_network(run):
    """An agent built with other network options gets a message naming both
    values, not a silent or a deep tensordict failure."""
    cfg = tiny(run)  # batch_norm 'none', shared trunk: the defaults
    agent = Agent(cfg, _spec(cfg))
    for source in (run / "checkpoint", run / "policy.pt"):
        with pytest.raises(
            CheckpointError, match=r"--batch-norm 'all' \(this network: 'none'\)"
        ):
            load_policy(agent, source)


def _spec(cfg):
    from torchrl.data import Bounded

    return Bounded(-cfg.max_step_rad, cfg.max_step_rad, (3,), dtype=torch.float32)


def test_a_checkpoint_of_fixrl_0_1_is_refused_then_converted_exactly(run, tmp_path):
    """A state with NumPy's RNG state as an ndarray (fixrl 0.1) is refused with the
    conversion command; the command needs --trust; the converted state loads safely
    with the same RNG stream and the network settings from the run's config."""
    copy = tmp_path / "old"
    shutil.copytree(run, copy)
    folder = copy / "checkpoint"
    state = load_state(folder / STATE)
    safe_numpy = state["rng"]["numpy"]
    np.random.set_state(
        {
            **safe_numpy,
            "state": {
                "key": safe_numpy["state"]["key"].numpy().astype(np.uint32),
                "pos": safe_numpy["state"]["pos"],
            },
        }
    )
    state["rng"]["numpy"] = np.random.get_state()  # the legacy tuple, ndarray inside
    torch.save(state, folder / STATE)
    manifest = json.loads((folder / MANIFEST).read_text())
    del manifest["policy"]  # fixrl 0.1 recorded none
    manifest["files"] = checksums(folder)
    (folder / MANIFEST).write_text(json.dumps(manifest))

    with pytest.raises(UnsafeCheckpoint, match="convert_checkpoint --trust"):
        load_checkpoint(folder, buffer=None)
    with pytest.raises(SystemExit):
        convert_checkpoint.main([str(folder)])
    convert_checkpoint.main([str(folder), "--trust"])
    converted = load_checkpoint(folder, buffer=None)
    assert converted["rng"]["numpy"]["state"]["pos"] == safe_numpy["state"]["pos"]
    assert torch.equal(
        converted["rng"]["numpy"]["state"]["key"], safe_numpy["state"]["key"]
    )
    assert json.loads((folder / MANIFEST).read_text())["policy"]["batch_norm"] == "all"
    with pytest.raises(CheckpointError, match="nothing to do"):
        convert_checkpoint.main([str(folder), "--trust"])


def test_numpy_rng_state_round_trips_exactly():
    """The stored form of NumPy's state restores the same stream, a cached
    Gaussian included."""
    from fixrl.training.checkpoint import set_numpy_rng_state

    np.random.seed(7)
    np.random.standard_normal()  # leaves a cached Gaussian
    state = numpy_rng_state()
    expected = np.random.standard_normal(4)
    np.random.seed(8)
    set_numpy_rng_state(state)
    assert np.array_equal(np.random.standard_normal(4), expected)
