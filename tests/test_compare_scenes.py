"""studies/compare_scenes.py: per-object ratios of two detection studies."""

from conftest import load_study


def _module():
    return load_study("compare_scenes")


def _study(medians: dict[str, float], distractors: int = 0) -> dict:
    per_object = {o: {"median_px": m, "impulse_rate": 0.01} for o, m in medians.items()}
    near = {"all": {"median_px": 1.0, "impulse_rate": 0.01}, "per_object": per_object}
    return {"variants": {"rgb-blob-floor": {"near": near}},
            "config": {"distractors": distractors}}  # fmt: skip


def test_the_worst_object_and_the_bound():
    compare = _module()
    base = _study({"cube": 1.0, "ball": 2.0})
    result = compare.compare(base, _study({"cube": 1.2, "ball": 3.4}, 4), 1.5)
    r = result["rgb-blob-floor"]
    assert r["worst"] == "ball" and abs(r["worst_ratio"] - 1.7) < 1e-9
    assert not r["within_bound"] and abs(r["objects"]["cube"]["ratio"] - 1.2) < 1e-9
    text = compare.markdown(result, base, _study({}, 4), 1.5)
    assert "other: distractors=4" in text and "| ball | 2.00 | 3.40 | 1.70 |" in text


def test_a_study_rendered_at_another_size_says_so():
    compare = _module()
    base, other = _study({"cube": 1.0}), _study({"cube": 1.1})
    other["config"]["image_size"] = 100
    text = compare.markdown(compare.compare(base, other, 1.5), base, other, 1.5)
    assert "Reference scene: the paper's; other: image_size=100." in text
