"""studies/sb3_side_by_side_report.py on synthetic reports: known episodes in, known
case means, ratios to SB3, intervals and greedy points out."""

import json

import pytest
from conftest import load_study

from fixrl.training.logs import GREEDY_KEY
from fixrl.training.run_folder import RunFolder


def _side(path, errors: dict[str, list[float]], episodes: bool = True, match=True):
    """An ``examples/sb3_supervised.py --fixrl`` report with these policies."""
    stats = {
        s: {f"fixrl_{n}": {"mean": sum(e) / len(e)} for n, e in errors.items()}
        for s in ("train", "test")
    }
    report = {
        "command": "python examples/sb3_supervised.py ...",
        "fixrl": {n: {} for n in errors},
        "placements_match": {f"{n}/train": match for n in errors},
        "eval_episodes_per_set": 2,
        "final_e_p_px": stats,
    }
    if episodes:
        report["errors_px"] = {
            s: {f"fixrl_{n}": e for n, e in errors.items()} for s in ("train", "test")
        }
    path.write_text(json.dumps(report))
    return str(path)


def _sac(path, train=4.0, test=5.0):
    path.write_text(
        json.dumps(
            {
                "algo": "sac",
                "final_e_p_px": {
                    "train": {"sac": {"mean": train}},
                    "test": {"sac": {"mean": test}},
                },
            }
        )
    )
    return str(path)


def test_seeds_pool_into_cases_with_their_ratio_to_sb3(tmp_path):
    study = load_study("sb3_side_by_side_report")
    old = _side(tmp_path / "old.json", {"s0": [20.0, 20.0]}, episodes=False)
    new = _side(
        tmp_path / "new.json",
        {"s1": [10.0, 10.0], "fast_s0": [4.0, 4.0], "fast_s1": [6.0, 8.0]},
    )
    run = RunFolder(tmp_path / "runs" / "fast_s1")
    run.scalar(GREEDY_KEY).parent.mkdir(parents=True)
    run.scalar(GREEDY_KEY).write_text("5000,9.0\n10000,5.5\n")
    argv = ["--side", old, new, "--sac", _sac(tmp_path / "sac.json")]
    argv += ["--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]
    r = study.main(argv)
    default, fast = r["cases"]["default"], r["cases"]["fast"]
    assert default["seeds"] == [0, 1] and fast["seeds"] == [0, 1]
    assert default["train"]["mean"] == pytest.approx(15.0)
    assert default["train"]["ci"] is None  # seed 0's report holds no episodes
    assert fast["train"]["mean"] == pytest.approx(5.5)
    assert fast["train"]["ratio_to_reference"] == pytest.approx(5.5 / 4.0)
    assert fast["test"]["ratio_to_reference"] == pytest.approx(5.5 / 5.0)
    lo, hi = fast["train"]["ci"]
    assert 4.0 <= lo < 5.5 < hi <= 8.0  # seeds (4, 4) and (6, 8), then episodes
    assert fast["train"]["ratio_ci"] == pytest.approx([lo / 4.0, hi / 4.0])
    assert fast["greedy_px"] == [None, 5.5]
    text = (tmp_path / "out" / "report.md").read_text()
    assert "| fast | 0, 1 | 5.50 [" in text and "2 episodes per set" in text


def test_a_report_on_other_placements_or_a_bad_name_is_refused(tmp_path):
    study = load_study("sb3_side_by_side_report")
    sac = _sac(tmp_path / "sac.json")
    other = _side(tmp_path / "other.json", {"s0": [1.0]}, match=False)
    with pytest.raises(SystemExit):
        study.main(["--side", other, "--sac", sac, "--out", str(tmp_path / "o")])
    unnamed = _side(tmp_path / "unnamed.json", {"fast": [1.0]})
    with pytest.raises(SystemExit):
        study.main(["--side", unnamed, "--sac", sac, "--out", str(tmp_path / "o")])
