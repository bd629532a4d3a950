"""The ablation notebooks execute end to end with a tiny budget (papermill)."""

from pathlib import Path

import papermill as pm
import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.parametrize("name", ["ablation_state_space", "ablation_reward"])
def test_notebook_runs_with_a_tiny_budget(name, tmp_path):
    out = tmp_path / "out"
    pm.execute_notebook(
        str(NOTEBOOKS / f"{name}.ipynb"),
        str(tmp_path / f"{name}.ipynb"),
        parameters=dict(
            BUDGET_STEPS=1600, EPISODES=20, OUT=str(out), SHIPPED=str(tmp_path / "no-shipped-runs")
        ),
        cwd=str(NOTEBOOKS),
        kernel_name="python3",
        progress_bar=False,
    )
    assert (out / "scores.json").is_file()
    assert (out / "training_curves.png").stat().st_size > 1000
