"""The controlled impulse study: its sweep cases and its report, from run folders."""

import json
from pathlib import Path

import pytest

from fixrl import keys
from fixrl.cli import build_config
from fixrl.config.learner import LearnerConfig, parse_learner_args
from fixrl.config.saved import save_learner_config
from fixrl.experiments import ablation
from fixrl.experiments.impulse_report import impulse_study, write_impulse_report
from fixrl.training.reward_env import build_env, make_gp_filter


def _run(root: Path, name: str, config: dict, errors: list[float], scalars: dict):
    """A finished run folder: config, per-step e_p, evaluation, metric scalars."""
    run = root / name
    (run / "evaluation").mkdir(parents=True)
    cfg = LearnerConfig(**{"total_steps": 350, "detection": "exact", **config})
    save_learner_config(cfg, run / "config.json")
    (run / "fixation_error.csv").write_text("step,fixation_error_px\n1,9.0\n")
    (run / "evaluation" / "table.json").write_text("{}")
    for object_set in ("train", "test"):
        (run / "evaluation" / f"errors_{object_set}.csv").write_text(
            "fixation_error_px\n" + "\n".join(map(str, errors)) + "\n"
        )
    scalars_dir = run / "metrics" / "scalars"
    scalars_dir.mkdir(parents=True)
    for metric, values in scalars.items():
        rows = "".join(f"{175 * (i + 1)},{v}\n" for i, v in enumerate(values))
        (scalars_dir / f"{metric}.csv").write_text(rows)
    return run


def _impulse(rate, length=1, reward="filtered", two_step=False):
    return {
        "reward": reward,
        "impulse_rate": rate,
        "impulse_run_length": length,
        "filter_two_step": two_step,
    }


def test_the_report_reads_each_runs_own_config(tmp_path):
    runs = [
        _run(
            tmp_path,
            "a",
            _impulse(0.03, reward="noisy"),
            [6.0, 6.0],
            {"loss_value": [9.0, 9.0, 9.0, 9.0, 0.2, 0.4]},  # last fifth: 0.2, 0.4
        ),
        _run(
            tmp_path,
            "b",
            _impulse(0.03),
            [2.0, 4.0],
            {"filter_precision": [0.1, 0.45], "filter_recall": [0.5, 0.9]},
        ),
        _run(
            tmp_path,
            "c",
            _impulse(0.03, two_step=True),
            [2.0, 2.0],
            {"filter_precision": [0.8], "filter_recall": [0.85]},
        ),
        _run(tmp_path, "d", _impulse(0.1, length=5, reward="noisy"), [5.0], {}),
        _run(tmp_path, "g", _impulse(0.0, reward="noisy"), [3.0, 3.0], {}),
        # not study runs: the detector's reward, a supervised run, an unfinished run
        _run(
            tmp_path, "e", {"reward": "filtered", "detection": "autoencoder"}, [1.0], {}
        ),
        _run(tmp_path, "f", {"reward": "supervised"}, [1.0], {}),
        tmp_path / "never_ran",
    ]
    study = impulse_study(runs, bootstrap=200)
    cells = {(c["run_length"], c["rate"]): c for c in study["cells"]}
    assert set(cells) == {(1, 0.0), (1, 0.03), (5, 0.1)}
    three = cells[1, 0.03]
    assert set(three["rules"]) == {"noisy", "filtered", "two_step"}
    assert three["rules"]["filtered"]["test"]["mean"] == 3.0
    # the last value each run logged: the filter over the whole run
    assert three["rules"]["filtered"]["filter_precision"] == 0.45
    assert three["rules"]["two_step"]["filter_recall"] == 0.85
    assert three["rules"]["noisy"]["filter_precision"] is None
    assert three["rules"]["noisy"]["critic_loss"] == pytest.approx(0.3)
    assert three["rules"]["filtered"]["critic_loss"] is None  # not logged
    ratio = three["ratios"]["noisy/filtered"]["test"]
    assert ratio["value"] == pytest.approx(2.0)
    lo, hi = ratio["interval"]
    assert 1.5 - 1e-9 <= lo <= 2.0 <= hi <= 3.0 + 1e-9  # filtered's episodes 2 and 4
    assert three["ratios"]["noisy/two_step"]["test"]["interval"] == pytest.approx(
        [3.0, 3.0]
    )
    # what the impulses cost: noisy at 3 % over the clean (rate 0) noisy run
    assert three["ratios"]["noisy/clean"]["test"]["value"] == pytest.approx(2.0)
    assert three["ratios"]["noisy/clean"]["train"]["interval"] == pytest.approx(
        [2.0, 2.0]
    )
    assert set(cells[5, 0.1]["ratios"]) == {"noisy/clean"}  # no filtered run there
    assert cells[1, 0.0]["ratios"] == {}
    assert study["total_steps"] == [350] and study["seeds"] == [0]

    study = write_impulse_report(tmp_path / "report", runs)
    md = (tmp_path / "report" / "impulse_study.md").read_text()
    assert (
        "| isolated | 3 % (5.9%) | 6.00 / 6.00 | 3.00 / 3.00 | 2.00 / 2.00 | 2.00 ["
        in md
    )
    assert "| 0.45 / 0.90 | 0.80 / 0.85 | 0.300 / - / - | 1 / 1 / 1 | 2 |" in md
    assert (tmp_path / "report" / "impulse_study.png").stat().st_size > 0
    assert json.loads((tmp_path / "report" / "impulse_study.json").read_text())
    assert write_impulse_report(tmp_path / "none", runs[5:]) is None
    assert not (tmp_path / "none").exists()


def test_the_two_step_case_and_the_impulse_preset_wire_the_learner():
    def learner(case):
        cfg = build_config(
            ablation.AblationConfig,
            {"preset": "impulse", "sweep_dir": "unused"},
            ablation.PRESETS,
        )
        return cfg, parse_learner_args(ablation.learner_argv(cfg, case, 0, Path("x")))

    study, two_step = learner("impulse3_twostep")
    assert (two_step.reward, two_step.detection, two_step.impulse_rate) == (
        "filtered",
        "exact",
        0.03,
    )
    assert two_step.filter_two_step and make_gp_filter(two_step).two_step
    assert (two_step.total_steps, two_step.eval_episodes) == (52_500, 500)
    assert study.cases[:3] == (
        "impulse1p5_noisy",
        "impulse1p5_filtered",
        "impulse1p5_twostep",
    )
    assert len(study.cases) == 15 and "impulse30_twostep" not in study.cases
    assert study.seeds == (0,) and "impulse0_twostep" not in study.cases
    runs = {(r.case, r.seed) for r in ablation.plan(study)}
    assert len(runs) == 19  # seeds 0-2 for noisy and filtered at the paper's rate
    assert {s for c, s in runs if c == "impulse1p5_filtered"} == {0, 1, 2}
    assert {s for c, s in runs if c == "impulse1p5_twostep"} == {0}
    subset = ablation.parse_args(
        ["--preset", "impulse", "--cases", "impulse1p5_noisy", "impulse3_noisy"]
    )
    assert subset.case_seeds == ("impulse1p5_noisy=0,1,2",)  # follows --cases
    assert all(c in ablation.CASES for c in study.cases)
    _, paper_test = learner("impulse3_filtered")
    assert not paper_test.filter_two_step
    env = build_env(two_step, object_set="train", seed=0, training=True)
    nxt = env.rollout(3)["next"]
    assert nxt[keys.DETECTION_CHANGE_2_PX].shape == (3, 2)
    env.close()
