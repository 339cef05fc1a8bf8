"""End-to-end tests of recipes/ddpg_filtered.py on tiny instances (real env and AE)."""

import json
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes"))

import ddpg_filtered  # noqa: E402
from ddpg_loop import buffer_size  # noqa: E402


def tiny(run_dir: Path, **overrides) -> ddpg_filtered.Config:
    return ddpg_filtered.build_config(
        ddpg_filtered.Config,
        {"preset": "tiny", "run_dir": str(run_dir), "progress": False, **overrides},
        ddpg_filtered.PRESETS,
    )


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    path = tmp_path_factory.mktemp("fixrl_cache")
    mp.setenv("FIXRL_CACHE", str(path))
    yield path
    mp.undo()


@pytest.fixture(scope="module")
def full_run(cache, tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "uninterrupted"
    table = ddpg_filtered.main(tiny(run))
    return run, table


def _manifest(run: Path) -> dict:
    return json.loads((run / "checkpoint" / "manifest.json").read_text())


def _rows(run: Path) -> int:
    return len((run / "fixation_error.csv").read_text().splitlines()) - 1


def test_tiny_run_writes_logs_checkpoint_and_table(full_run):
    """A tiny filtered run leaves CSV, offline wandb, a checkpoint, a finite table."""
    run, table = full_run
    assert (run / "config.json").is_file()
    assert _rows(run) == 350
    assert list((run / "metrics").rglob("*.csv")), "no CSV metrics written"
    assert list((run / "wandb").glob("offline-run-*")), "no offline wandb run"
    assert _manifest(run)["step"] == 350
    stats = json.loads((run / "evaluation" / "table.json").read_text())
    assert set(stats) == {"train", "test"}
    assert all(
        math.isfinite(stats[s][k]) for s in stats for k in ("mean", "median", "std")
    )
    assert table == stats
    assert (run / "evaluation" / "cdf.png").stat().st_size > 0
    assert (run / "evaluation" / "evaluation.gif").stat().st_size > 0


def test_killed_run_resumes_to_the_same_end(full_run, tmp_path):
    """Stopped half-way then resumed: same final step and buffer as uninterrupted."""
    run, _ = full_run
    other = tmp_path / "interrupted"
    assert ddpg_filtered.main(tiny(other, stop_after=175)) == {}
    assert _manifest(other)["step"] == 175
    with open(other / "fixation_error.csv", "a") as f:  # steps a kill would lose
        f.writelines(f"{t},1.0\n" for t in range(176, 191))
    ddpg_filtered.main(tiny(other, resume=True))
    assert _manifest(other)["step"] == _manifest(run)["step"] == 350
    assert _rows(other) == _rows(run)
    rows = (other / "fixation_error.csv").read_text().split()
    steps = [r.split(",")[0] for r in rows]
    assert len(set(steps[1:])) == 350  # no step logged twice
    sizes = [
        json.loads((r / "evaluation" / "table.json").read_text()) for r in (run, other)
    ]
    assert sizes[0].keys() == sizes[1].keys()
    assert buffer_size(other / "checkpoint") == buffer_size(run / "checkpoint")


def test_async_collector_learns_and_resumes(cache, tmp_path):
    """The default collector (env in a worker process): a tiny run stopped half-way
    resumes to the same final step, with every step logged once and a finite table.
    (Its buffer size is not compared: async batches race the weight updates.)"""
    run = tmp_path / "async"
    opts = dict(collector="async", video_episodes=0, eval_episodes=2)
    assert ddpg_filtered.main(tiny(run, stop_after=175, **opts)) == {}
    assert _manifest(run)["step"] == 175
    table = ddpg_filtered.main(tiny(run, resume=True, **opts))
    assert _manifest(run)["step"] == 350
    steps = [r.split(",")[0] for r in (run / "fixation_error.csv").read_text().split()]
    assert len(steps[1:]) == len(set(steps[1:])) == 350
    assert 0 < buffer_size(run / "checkpoint") <= 350
    assert all(math.isfinite(table[s]["mean"]) for s in ("train", "test"))


def test_fresh_run_refuses_an_existing_run_folder(full_run):
    """A run folder with a checkpoint is not overwritten without --resume."""
    run, _ = full_run
    with pytest.raises(FileExistsError, match="--resume"):
        ddpg_filtered.main(tiny(run))


def test_resume_with_other_options_fails_clearly(full_run):
    """A checkpoint from another configuration is refused with an explicit message."""
    run, _ = full_run
    with pytest.raises(RuntimeError, match="another configuration"):
        ddpg_filtered.main(tiny(run, resume=True, gamma=0.7))


def test_bad_options_fail_clearly(tmp_path):
    """A bad reward case or checkpoint period names the value and the fix."""
    with pytest.raises(ValueError, match="reward must be"):
        ddpg_filtered.main(tiny(tmp_path, reward="magic"))
    with pytest.raises(ValueError, match="multiple of"):
        ddpg_filtered.main(tiny(tmp_path, checkpoint_every=100))


def test_eval_only_on_a_checkpoint(full_run, tmp_path):
    """--eval-only --checkpoint evaluates a saved policy alone (Algorithm 2)."""
    run, _ = full_run
    argv = [
        "--preset",
        "tiny",
        "--eval-only",
        "--checkpoint",
        str(run / "checkpoint"),
        "--run-dir",
        str(tmp_path / "eval"),
        "--progress",
        "false",
    ]
    cfg = ddpg_filtered.parse_args(argv)
    assert cfg.eval_only is True and cfg.progress is False
    table = ddpg_filtered.main(cfg)
    assert table["test"]["n"] == cfg.eval_episodes
    assert (tmp_path / "eval" / "evaluation" / "table.md").is_file()
    per_object = json.loads(
        (tmp_path / "eval" / "evaluation" / "per_object.json").read_text()
    )
    assert sum(s["n"] for s in per_object["test"].values()) == cfg.eval_episodes


def test_shared_trunk_is_stepped_by_the_critic_optimizer_only(cache, tmp_path):
    """pi's optimizer holds its head; the shared trunk belongs to Q's optimizer."""
    from ddpg_parts import Agent, build_env

    cfg = tiny(tmp_path)
    assert cfg.shared_trunk and cfg.batch_norm == "none"
    env = build_env(cfg, object_set="train", seed=0, training=False)
    agent = Agent(cfg, env)
    env.close()
    assert agent.actor_net.trunk is agent.critic_net.trunk

    def ids(opt):
        return {id(p) for g in opt.param_groups for p in g["params"]}

    trunk = {id(p) for p in agent.critic_net.trunk.parameters()}
    head = {id(p) for p in agent.actor_net.head.parameters()}
    assert ids(agent.actor_opt) == head
    assert trunk <= ids(agent.critic_opt)


def test_diagnose_policy_on_a_checkpoint(full_run, tmp_path):
    """benchmarks/diagnose_policy.py reads a run's checkpoint and config, finite."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import diagnose_policy

    run, _ = full_run
    d = diagnose_policy.diagnose(run / "checkpoint", run / "config.json", 3, seed=1)
    assert len(d["e_p"]) == 3 and len(d["dq_segment"]) == 3
    assert all(len(v) == len(diagnose_policy.SEGMENT) for v in d["dq_segment"])
    assert all(math.isfinite(x) for x in d["cos_grad_eval"] + d["e_p"])
    assert "end states" in diagnose_policy.summary(d)
