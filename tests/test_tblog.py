"""``--tensorboard``: the event files hold the same scalars as the CSVs (skipped without the extra)."""
import pandas as pd
import pytest

import dr2_lite as dr2
from dr2_lite.config import ConfigError

event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


def _scalars(folder):
    acc = event_accumulator.EventAccumulator(str(folder), size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_tensorboard_holds_the_csv_scalars(tmp_path):
    run = dr2.train(agent="sac", task="cartpole_swingup-states+noise2", variant="dr2", budget="ci", env_steps=2000,
                    out=tmp_path / "run", progress=False, tensorboard=True)
    scalars = _scalars(tmp_path / "run" / "tensorboard")
    for prefix, log in (("eval", run.eval), ("train", run.train)):
        numeric = [c for c in log.columns if pd.api.types.is_numeric_dtype(log[c])
                   and c not in ("seed", "env_step") and log[c].notna().all()]
        assert numeric and {f"{prefix}/{c}" for c in numeric} <= set(scalars), (prefix, numeric, sorted(scalars))
        for column in numeric:
            steps, values = zip(*scalars[f"{prefix}/{column}"])
            assert list(steps) == log["env_step"].tolist()
            assert list(values) == pytest.approx(log[column].astype(float).tolist(), rel=1e-6)
    assert "train/rr_loss" in scalars  # DR2's logs come along


def test_tensorboard_missing_is_one_clear_error(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_tensorboard(name, *args, **kwargs):
        if name.startswith("torch.utils.tensorboard"):
            raise ImportError("No module named 'tensorboard'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tensorboard)
    with pytest.raises(ConfigError, match="pip install 'dr2_lite\\[tensorboard\\]'"):
        dr2.train(task="cartpole_swingup-states", budget="ci", out=tmp_path / "x", tensorboard=True)
    assert not (tmp_path / "x").exists()  # refused before the folder was made
