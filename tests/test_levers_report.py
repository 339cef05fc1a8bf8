"""studies/levers_report.py on synthetic run folders: known final errors, greedy
curves and rates in, known means, ratios and learning speed out."""

import json
from pathlib import Path

import pytest
from conftest import load_study

from fixrl.config.learner import LearnerConfig
from fixrl.config.saved import save_learner_config
from fixrl.training.logs import GREEDY_KEY
from fixrl.training.run_folder import TABLE, RunFolder


def _module():
    return load_study("levers_report")


def _run(root: Path, name: str, final: dict, greedy: list, rate: float) -> None:
    """A finished run: each set's errors of mean ``final[set]``, the greedy curve
    ``greedy`` as (step, px), ``steps_per_s`` at ``rate``."""
    run = RunFolder(root / name)
    run.evaluation.mkdir(parents=True)
    save_learner_config(LearnerConfig(total_steps=2000, eval_episodes=4), run.config)
    (run.path / "fixation_error.csv").write_text("step,fixation_error_px\n1,9.0\n")
    per_object = {}
    for s, level in final.items():
        errors = [level - 0.5, level + 0.5, level - 1.0, level + 1.0]
        run.errors(s).write_text("fixation_error_px\n" + "\n".join(map(str, errors)))
        per_object[s] = {"small": {"mean": level + 1.0}, "big": {"mean": level - 1}}
    run.per_object.write_text(json.dumps(per_object))
    (run.evaluation / TABLE).write_text("{}")
    run.scalars.mkdir(parents=True)
    run.scalar(GREEDY_KEY).write_text("".join(f"{s},{v}\n" for s, v in greedy))
    run.scalar("steps_per_s").write_text(f"175,{rate}\n350,{rate}\n")


def test_the_report_puts_each_lever_beside_the_baseline(tmp_path):
    module = _module()
    sets = {"train": 3.0, "test": 4.0, "eval": 6.0}
    _run(tmp_path, "filtered_s0", sets, [(500, 20), (1000, 6), (2000, 4)], 40.0)
    faster = [(500, 8), (1000, 4.5), (1500, 6), (2000, 3)]
    _run(tmp_path, "lever_actor_lr_s0", {"train": 1.5, "test": 2.0, "eval": 2.4},
         faster, 30.0)  # fmt: skip
    _run(tmp_path, "lever_actor_lr_s1", {"train": 2.5, "test": 3.0, "eval": 3.6},
         [(500, 9), (1000, 4), (2000, 2)], 34.0)  # fmt: skip
    (tmp_path / "lever_td3_s0").mkdir()  # unfinished: left out
    out = tmp_path / "report"
    argv = ["--sweep-dir", str(tmp_path), "--out", str(out), "--at-step", "1000"]
    report = module.main(argv)
    assert list(report["cases"]) == ["filtered", "lever_actor_lr"]
    base, lever = report["cases"]["filtered"], report["cases"]["lever_actor_lr"]
    assert lever["seeds"] == 2 and lever["final"]["train"] == pytest.approx(2.0)
    assert lever["vs_baseline"]["test"] == pytest.approx(2.5 / 4.0)
    assert base["eval_over_test"] == pytest.approx(1.5)
    assert base["greedy_stays_below"] == 2000 and base["greedy_at_step"] == 6
    # seed 0 stays below from 2000 (it rose to 6 at 1500), seed 1 from 1000
    assert lever["greedy_stays_below"] == 2000
    assert lever["greedy_at_step"] == pytest.approx((4.5 + 4) / 2)
    assert lever["rate_vs_baseline"] == pytest.approx(32.0 / 40.0)
    name, worst = lever["per_seed"][0]["worst_eval_object"]
    assert name == "small" and worst == pytest.approx(3.4)
    assert "--actor-lr" in lever["options"]
    text = (out / "report.md").read_text()
    assert "| lever_actor_lr | 2.00 | 2.50 | 3.00 |" in text
    assert (out / "levers.png").stat().st_size > 0
    assert json.loads((out / "report.json").read_text())["baseline"] == "filtered"


def test_no_finished_run_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit, match="no finished lever runs"):
        _module().main(["--sweep-dir", str(tmp_path), "--out", str(tmp_path / "o")])
