"""fixrl's imports run one way: envs <- transforms/models <- pretrain/config <- ddpg
<- training <- evaluation <- experiments.

Every ``import fixrl.X`` / ``from fixrl.X import`` in a module (also inside
functions) must name a package of the same or a lower layer."""

import ast
from pathlib import Path

import fixrl

PACKAGE = Path(fixrl.__file__).parent
LAYER = {
    "constants": 0,
    "keys": 0,
    "assets": 0,
    "options": 0,
    "cli": 0,
    "envs": 1,
    "transforms": 2,
    "models": 2,
    "pretrain": 3,
    "config": 3,
    "gym_task": 3,  # the gymnasium task: the transforms + pretraining behind gym
    "ddpg": 4,
    "training": 5,
    "evaluation": 6,
    "experiments": 7,
}


def _layer(module: str) -> int:
    parts = module.split(".")
    if parts[0] != "fixrl":
        raise ValueError(module)
    return LAYER[parts[1]] if len(parts) > 1 else -1


def _imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
            if node.module == "fixrl":  # from fixrl import keys
                names += [f"fixrl.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names]
    return [n for n in names if n.split(".")[0] == "fixrl" and n != "fixrl"]


def test_imports_point_down_the_layers():
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        module = ".".join(rel.parts).removesuffix(".__init__")
        if module == "fixrl":
            continue
        mine = _layer(module)
        wrong += [
            f"{module} (layer {mine}) imports {name} (layer {_layer(name)})"
            for name in _imports(path)
            if _layer(name) > mine
        ]
    assert not wrong, "\n".join(wrong)


def test_the_shared_constants_import_nothing():
    """fixrl.constants is read by every layer: it imports nothing at all."""
    tree = ast.parse((PACKAGE / "constants.py").read_text())
    assert not [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
