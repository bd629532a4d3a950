"""The ablation notebooks execute end to end with a tiny budget (papermill)."""

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"


# The notebooks train from the smoke config here (the shipped `ours` is theirs by
# default), whose programs the other tests compile too. Each variant and scene family is
# a program to compile. The state-space notebook runs
# two variants (the proposed state and one ablation) on one scene family; the reward
# notebook its dynamic schedule, whose programs are the proposed variant's, on two.
SCENES = {"ablation_state_space": ["dynamic-3"], "ablation_reward": ["dynamic-3", "dynamic-5"]}
EXTRA = {
    "ablation_state_space": {"ONLY": ["no-deltas"]},
    "ablation_reward": {"ONLY": ["dynamic"]},
}


@pytest.mark.parametrize("name", ["ablation_state_space", "ablation_reward"])
def test_notebook_runs_with_a_tiny_budget(name, tmp_path):
    import papermill as pm  # here, not at collection: it takes 0.7 s to import

    out = tmp_path / "out"
    pm.execute_notebook(
        str(NOTEBOOKS / f"{name}.ipynb"),
        str(tmp_path / f"{name}.ipynb"),
        parameters=dict(
            BUDGET_STEPS=1600,
            CONFIG=str(ROOT / "configs" / "smoke.yaml"),
            EPISODES=20,
            OUT=str(out),
            SHIPPED=str(tmp_path / "no-shipped-runs"),
            SCENES=SCENES[name],
            **EXTRA[name],
        ),
        cwd=str(NOTEBOOKS),
        kernel_name="python3",
        progress_bar=False,
    )
    scores = json.loads((out / "scores.json").read_text())
    assert scores and all(set(row) == set(SCENES[name]) for row in scores.values())
    assert (out / "training_curves.png").stat().st_size > 1000
