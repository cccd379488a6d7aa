"""The confounder lab: task names, the confounder dimensions' behaviour, the state agent, a real CLI run."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dr2_lite.agents import UnknownAgentError, make_agent
from dr2_lite.resolve import agent_config
from dr2_lite.envs import check_task, make_env, task_kind
from dr2_lite.lab import NOISE_STD, UnknownLabTaskError, parse_lab_task
from dr2_lite.replay import ReplayBuffer

TASK = "cartpole_swingup-states+noise3+spurious5"


def _episode(env, seed=0, steps=60):
    rng = np.random.default_rng(seed)
    obs = [env.reset()[0]]
    for _ in range(steps):
        obs.append(env.step(env.random_action(rng))[0])
    return np.array(obs)


def test_names_parse_and_bad_names_list_the_valid_forms():
    lab = parse_lab_task(TASK)
    assert (lab.base, lab.noise, lab.spurious) == ("cartpole_swingup", 3, 5)
    assert lab.name == TASK and lab.oracle == "cartpole_swingup-states"
    assert parse_lab_task("cartpole_swingup-states+noise0").name == "cartpole_swingup-states"
    assert check_task(TASK) == check_task("cartpole_swingup") and task_kind(TASK) == "continuous"
    for bad, why in [("cartpole_swingup-states+noise-2", "negative count"),
                     ("cartpole_swingup-states+blur4", "unknown confounder 'blur4'"),
                     ("cartpole_swingup-states+noise2+noise3", "given twice"),
                     ("pong-states", "must be one of"), ("cartpole_swingup-statesx", "'x' after")]:
        with pytest.raises(UnknownLabTaskError, match=why) as err:
            make_env(bad)
        assert "valid forms:" in str(err.value) and "\n" not in str(err.value)


def test_layout_shapes_and_seeding():
    env = make_env(TASK, seed=3)
    assert env.frame_shape == (5 + 3 + 5,) and env.frame_stack == 1
    assert list(env.kinds()) == ["state"] * 5 + ["noise"] * 3 + ["spurious"] * 5
    assert env.layout[8] == "spurious:position0" and env.layout[12] == "spurious:velocity1"
    a, b = _episode(env), _episode(make_env(TASK, seed=3))
    assert a.dtype == np.float32 and np.array_equal(a, b)
    assert not np.array_equal(a, _episode(make_env(TASK, seed=4)))


def test_spurious_dims_track_their_state_in_training_and_flip_in_evaluation():
    train, evaluation = _episode(make_env(TASK, seed=1), steps=120), _episode(make_env(TASK, seed=1, mode="eval"), steps=120)
    for obs, sign in ((train, 1.0), (evaluation, -1.0)):
        for j in range(5):
            tracked, spurious = obs[:, j], obs[:, 8 + j]
            if tracked.std() > 0.05:
                assert sign * np.corrcoef(tracked, spurious)[0, 1] > 0.9
            assert np.abs(spurious - sign * tracked).mean() < 0.2
    noise = train[:, 5:8]
    assert abs(noise.std() - NOISE_STD) < 0.2
    assert max(abs(np.corrcoef(noise[:, i], train[:, j])[0, 1]) for i in range(3) for j in range(5)) < 0.4
    assert np.array_equal(train[:, :5], evaluation[:, :5])  # same physics: only the confounders differ


def test_env_state_round_trip_continues_identically():
    env = make_env(TASK, seed=2)
    _episode(env, steps=20)
    saved = json.loads(json.dumps(env.get_state()))
    first = _episode(env, seed=5, steps=10)
    env.set_state(saved)
    assert np.array_equal(first, _episode(env, seed=5, steps=10))


@pytest.mark.parametrize("encoder", ["mlp", "dimwise"])
def test_sac_learns_from_states_with_dr2_on_either_encoder(encoder):
    env = make_env(TASK, seed=0)
    cfg = agent_config("sac", TASK, {"state_encoder": encoder, "hidden_dim": 32}, batch_size=16)
    assert cfg.augmentation == "none"
    torch.manual_seed(0)
    agent = make_agent("sac", env, "dr2", cfg)
    width = 13 if encoder == "dimwise" else cfg.feature_dim
    assert agent.dr2.mask.weights().shape == (width,)
    replay = ReplayBuffer(200, env.frame_shape, env.action_shape, 1, np.float32, frame_dtype=np.float32)
    rng = np.random.default_rng(0)
    replay.start_episode(env.reset()[0])
    for _ in range(60):
        replay.add(env.random_action(rng), 1.0, env.step(env.random_action(rng))[0])
    before = agent.dr2.mask.weights().clone()
    logs = [agent.update(replay) for _ in range(4)]
    assert all(np.isfinite(v) for log in logs for v in log.values())
    assert not torch.equal(before, agent.dr2.mask.weights())
    assert agent.act(env.reset()[0]).shape == env.action_shape


def test_pixel_only_agents_refuse_lab_tasks():
    with pytest.raises(UnknownAgentError, match="pixels only.*takes: sac"):
        agent_config("curl", TASK)


CRASHING_CLI = Path(__file__).with_name("crashing_cli.py")


def _cli(*args, env=None, crash_at=None):
    command = [sys.executable, "-m", "dr2_lite"] if crash_at is None else [sys.executable, str(CRASHING_CLI), str(crash_at)]
    return subprocess.run([*command, *args], capture_output=True, text=True, env={**os.environ, **(env or {})},
                          timeout=600)


def test_a_tiny_lab_run_through_the_cli_logs_both_distributions_and_the_mask(tmp_path):
    """At ``ci``, a DR2 lab run killed mid-way and resumed gives the rows of an uninterrupted one."""
    args = ["train", "--agent", "sac", "--dr2", "--task", TASK, "--budget", "ci", "--seed", "1", "--threads", "1",
            "--no-progress", "--set", "hidden_dim=32"]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert _cli(*args, "--out", str(whole)).returncode == 0
    killed = _cli(*args, "--out", str(cut), crash_at=1500)
    assert killed.returncode == 3 and not (cut / "status.json").exists()
    resumed = _cli(*args, "--out", str(cut))
    assert resumed.returncode == 0, resumed.stderr
    import pandas as pd

    for name in ("eval.csv", "mask.csv", "meta_grad.csv"):
        a, b = pd.read_csv(whole / name), pd.read_csv(cut / name)
        pd.testing.assert_frame_equal(a.drop(columns=["eval_s"], errors="ignore"),
                                      b.drop(columns=["eval_s"], errors="ignore"))
    evals = pd.read_csv(whole / "eval.csv")
    assert list(evals.env_step) == [0, 1000, 2000] and evals.train_dist_return.notna().all()
    mask = pd.read_csv(whole / "mask.csv")
    assert [c for c in mask.columns if c.startswith("w")] == [f"w{i}" for i in range(50)]
    assert json.loads((whole / "config.json").read_text())["agent_config"]["augmentation"] == "none"


def _dimwise_dr2(task=TASK):
    env = make_env(task, seed=0)
    cfg = agent_config("sac", task, {"state_encoder": "dimwise", "hidden_dim": 16})
    torch.manual_seed(0)
    return make_agent("sac", env, "dr2", cfg), env


def test_input_gain_of_a_dimwise_mask_is_the_mask_itself():
    from dr2_lite.lab_diagnostics import input_gain

    agent, env = _dimwise_dr2()
    with torch.no_grad():
        agent.dr2.mask.logits.copy_(torch.linspace(-2, 2, 13))
    obs = _episode(env, steps=30)
    gain = input_gain(agent, obs)
    assert np.allclose(gain["effective_weight"], agent.dr2.mask.weights().detach().numpy(), atol=1e-5)
    base = make_agent("sac", env, "base", agent_config("sac", TASK, {"hidden_dim": 16}))
    assert np.allclose(input_gain(base, obs)["effective_weight"], 1.0)


def test_latent_input_gains_are_per_sample_gradients_of_the_mlp_encoder():
    from dr2_lite.lab_diagnostics import latent_input_gains

    env = make_env(TASK, seed=0)
    torch.manual_seed(0)
    agent = make_agent("sac", env, "base", agent_config("sac", TASK, {"hidden_dim": 16}))
    obs = _episode(env, steps=20)
    x = torch.as_tensor(obs).requires_grad_(True)
    h = agent.encoder(x)
    by_hand = np.stack([(torch.autograd.grad(h[:, k].sum(), x, retain_graph=True)[0] ** 2).mean(0).sqrt().numpy()
                        for k in range(h.shape[1])])  # samples are independent: d sum_n h_nk / d x_n = d h_nk / d x_n
    gains = latent_input_gains(agent, obs)
    assert gains.shape == (h.shape[1], obs.shape[1]) and np.allclose(gains, by_hand, rtol=1e-5, atol=1e-7)


def test_probe_sees_what_the_encoder_keeps_and_not_what_it_drops():
    from dr2_lite.lab_diagnostics import confounder_probe

    agent, env = _dimwise_dr2()
    with torch.no_grad():  # an encoder that passes the state and blocks every planted dimension
        agent.encoder.scale.copy_(torch.tensor([1.0] * 5 + [0.0] * 8))
    obs = np.concatenate([_episode(env, seed=s, steps=60) for s in range(4)])
    probe = confounder_probe(agent, obs, env.kinds())
    by_kind = probe.groupby("kind")["r2_h"].mean()
    assert by_kind["state"] > 0.99 and by_kind["noise"] < 0.05 and by_kind["spurious"] < 0.1


def test_effective_weights_over_training_read_a_dimwise_mask_csv_exactly(tmp_path):
    import pandas as pd

    from dr2_lite.lab_diagnostics import effective_weights_over_training

    agent, env = _dimwise_dr2()
    kinds = env.kinds()
    rows = {"env_step": [0, 1000], **{f"w{i}": [0.5, 0.9 if kinds[i] == "state" else 0.1] for i in range(13)}}
    pd.DataFrame(rows).to_csv(tmp_path / "mask.csv", index=False)
    table = effective_weights_over_training(agent, _episode(env, steps=30), tmp_path / "mask.csv", kinds)
    table = table.set_index(["env_step", "kind"])["weight"]
    assert table[(0, "noise")] == pytest.approx(0.5)
    assert table[(1000, "state")] == pytest.approx(0.9) and table[(1000, "spurious")] == pytest.approx(0.1)


def test_final_returns_and_intervals_name_the_oracle_and_order_the_distributions(tmp_path):
    import pandas as pd

    from dr2_lite.lab_analysis import final_returns, lab_intervals, reading

    for variant, task, shift in (("base", TASK, 200.0), ("dr2", TASK, 300.0), ("base", "cartpole_swingup-states", 800.0)):
        for seed in (1, 2, 3):
            run = tmp_path / f"sac-{variant}" / task / f"seed{seed}"
            run.mkdir(parents=True)
            pd.DataFrame({"agent": "sac", "variant": variant, "task": task, "seed": seed, "env_step": [0, 4000],
                          "episode_return": [0.0, shift + seed], "train_dist_return": [0.0, 800.0 + seed],
                          "budget": "small"}).to_csv(run / "eval.csv", index=False)
    final = final_returns(tmp_path)
    assert set(final["method"]) == {"base", "dr2", "oracle"} and (final["env_step"] == 4000).all()
    iqm = lab_intervals(final, reps=200).set_index(["method", "distribution"])
    assert iqm.loc[("oracle", "shifted evaluation"), "iqm"] == pytest.approx(802.0)
    assert iqm.loc[("base", "shifted evaluation"), "low"] <= 202.0 <= iqm.loc[("base", "shifted evaluation"), "high"]
    text = reading({"iqm": iqm.reset_index(), "final": final})
    # every seed's DR2 run is 100 above its base on the shifted distribution, and equal on the training one
    assert "dr2, shifted evaluation: +100 (t [+100, +100]" in text and "over 3 paired seeds; ahead on 3 of 3" in text
    assert "dr2, training: +0" in text and "cost the base 600" in text


def test_demo_trains_the_lab_pair_and_says_what_its_budget_shows(tmp_path):
    out = tmp_path / "demo"
    done = _cli("demo", "--budget", "ci", "--out", str(out), env={"OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    assert "train_distribution" in done.stdout and "shifted_evaluation" in done.stdout
    assert "only checks that the pipeline runs" in done.stdout
    import pandas as pd

    table = pd.read_csv(out / "final_scores.csv")
    assert list(table["variant"]) == ["base", "dr2"] and (table["env_step"] == 2000).all()
    assert (out / "learning_curve.png").stat().st_size > 10_000
    assert "DR2's mask, effective weight per observation kind" in done.stdout and "one seed shows" in done.stdout
    weights = pd.read_csv(out / "mask_weights.csv")
    assert set(weights["kind"]) == {"state", "noise", "spurious"} and weights["effective_weight"].between(0, 1).all()
    assert (out / "mask_weights.png").is_file()
