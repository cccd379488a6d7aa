"""Test-time distractions (dr2_lite/distractions.py): only pixels change, as each one states; seeded;
bad names and non-DMC tasks refused; SVEA's strong augmentations and loss by hand; the CLI end to end."""
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import torch

from dr2_lite import distractions as dis
from dr2_lite import images
from dr2_lite.augment import random_conv, random_overlay
from dr2_lite.envs import DMCEnv, make_env

TASK = "cartpole_swingup"
ACTIONS = [np.array([a], np.float32) for a in (0.9, -0.4, 0.2, 1.0, -1.0)]


def _play(env, seed):
    """Frames, rewards and physics states of one short episode under ACTIONS."""
    frame, info = env.reset(seed=seed)
    frames, rewards, states = [frame], [], [env.unwrapped._env.physics.get_state().copy()]
    for action in ACTIONS:
        frame, reward, terminated, truncated, _ = env.step(action)
        frames.append(frame), rewards.append(reward)
        states.append(env.unwrapped._env.physics.get_state().copy())
    return np.stack(frames), rewards, np.stack(states), info


@pytest.fixture(scope="module")
def clean():
    env = DMCEnv(TASK, seed=0, shadow_size=256)
    yield _play(env, seed=11)
    env.close()


@pytest.mark.parametrize("name", dis.DISTRACTIONS)
def test_only_pixels_change_and_a_seed_reproduces_them(clean, name):
    frames0, rewards0, states0, _ = clean
    env = dis.DistractedEnv(DMCEnv(TASK, seed=0, shadow_size=256), name, seed=0)
    frames, rewards, states, info = _play(env, seed=11)
    assert info["distraction"] == name
    assert rewards == rewards0  # same physics, same rewards
    np.testing.assert_array_equal(states, states0)
    changed = (frames != frames0).any(axis=1)  # (T, H, W): pixels that differ in any channel
    assert changed.mean() > 0.2, f"{name} changed only {changed.mean():.1%} of the pixels"
    if name in dis.VIDEO_COUNT:  # exactly the replaced pixels may differ
        replaced = env.replaced_pixels(84)
        assert not changed[-1][~replaced].any()
        assert replaced.mean() > 0.2
    else:
        model = env.unwrapped._env.physics.model
        np.testing.assert_allclose(model.mat_rgba[model.name2id("self", "material"), :3], env.colors["self_rgb"])
    again = dis.DistractedEnv(DMCEnv(TASK, seed=0, shadow_size=256), name, seed=0)
    np.testing.assert_array_equal(_play(again, seed=11)[0], frames)
    for e in (env, again):
        e.close()


def test_hard_video_also_replaces_the_floor_and_colours_vary_per_episode():
    easy = dis.DistractedEnv(DMCEnv(TASK, seed=0, shadow_size=256), "video_easy_proxy")
    hard = dis.DistractedEnv(DMCEnv(TASK, seed=0, shadow_size=256), "video_hard_proxy")
    easy.reset(seed=1), hard.reset(seed=1)
    sky, sky_and_floor = easy.replaced_pixels(84), hard.replaced_pixels(84)
    assert (sky <= sky_and_floor).all() and sky_and_floor.sum() > sky.sum() + 500  # the floor is large
    assert len(dis.proxy_videos("video_easy_proxy")) == 10 and len(dis.proxy_videos("video_hard_proxy")) == 100
    color = dis.DistractedEnv(DMCEnv(TASK, seed=0, shadow_size=256), "color_hard")
    color.reset(seed=1)
    first = dict(color.colors)
    color.reset(seed=2)
    assert not np.allclose(first["skybox_rgb"], color.colors["skybox_rgb"])
    np.testing.assert_allclose(color.colors["grid_rgb2"], np.clip(color.colors["grid_rgb1"] + 0.1, 0, 1))
    for e in (easy, hard, color):
        e.close()


def test_bad_names_and_tasks_are_refused():
    with pytest.raises(dis.UnknownDistractionError, match="valid: clean, color_easy, color_hard"):
        dis.check_distraction("video_hard")  # the proxy is named as one
    with pytest.raises(dis.UnknownDistractionError, match="not a DMC pixel task"):
        dis.DistractedEnv(make_env("Pong", seed=0), "color_hard")
    from dr2_lite.generalization import check_distractable
    with pytest.raises(dis.UnknownDistractionError, match="Atari games"):
        check_distractable("Pong")
    with pytest.raises(dis.UnknownDistractionError, match="Atari games"):
        check_distractable("cartpole_swingup-states+noise8")


def test_overlay_and_video_images_are_local_and_disjoint():
    overlay, video = images.image_files("overlay"), images.image_files("video")
    assert len(overlay) >= 20 and len(video) >= 20 and not set(overlay) & set(video)
    assert images.image_pool("overlay").shape[1:] == (168, 168, 3)


def test_random_overlay_and_random_conv_by_hand():
    x = torch.full((2, 9, 84, 84), 100, dtype=torch.uint8)
    image = torch.full((1, 3, 100, 100), 200.0)
    torch.testing.assert_close(random_overlay(x, image), torch.full((2, 9, 84, 84), 150.0))
    image[:, 1] = 0.0  # channel G of the image: every frame of the stack gets the same image
    out = random_overlay(x, image, alpha=0.25)
    torch.testing.assert_close(out[:, [1, 4, 7]], torch.full((2, 3, 84, 84), 75.0))
    torch.testing.assert_close(out[:, [0, 3, 6]], torch.full((2, 3, 84, 84), 125.0))
    conv = random_conv(x)
    assert conv.shape == x.shape and 0 <= conv.min() and conv.max() <= 255
    # a constant frame stays constant under a 3x3 conv with replicate padding, one kernel per sample
    assert torch.allclose(conv[0, 0], conv[0, 0, 0, 0].expand(84, 84))
    torch.testing.assert_close(conv[0, :3], conv[0, 3:6])  # the same kernel over the stacked frames
    with pytest.raises(ValueError, match="k\\*3 channels"):
        random_conv(torch.zeros(1, 4, 8, 8))


def test_random_overlay_matches_a_per_sample_reference():
    """Which image, which window, which flip: the same draws, computed sample by sample."""
    torch.manual_seed(3)
    x = torch.randint(0, 256, (4, 6, 84, 84), dtype=torch.uint8)
    images = torch.rand(5, 3, 100, 100) * 255
    torch.manual_seed(0)
    out = random_overlay(x, images, alpha=0.3)
    torch.manual_seed(0)
    pick, top, left = torch.randint(0, 5, (4,)), torch.randint(0, 17, (4,)), torch.randint(0, 17, (4,))
    flip = torch.rand(4) < 0.5
    for i in range(4):
        window = images[pick[i], :, top[i]:top[i] + 84, left[i]:left[i] + 84]
        window = window.flip(-1) if flip[i] else window
        torch.testing.assert_close(out[i], 0.7 * x[i].float() + 0.3 * window.repeat(2, 1, 1))
    assert flip.any() and not flip.all() and len(set(pick.tolist())) > 1  # the draws exercise both branches


def test_svea_loss_matches_a_hand_computation():
    from dr2_lite.agents.svea import SVEAAgent, SVEAConfig

    torch.manual_seed(0)
    cfg = SVEAConfig(hidden_dim=16, feature_dim=6, num_filters=4, svea_alpha=0.3, svea_beta=0.7)
    agent = SVEAAgent((9, 84, 84), (1,), cfg)
    obs = torch.randint(0, 256, (4, 9, 84, 84), dtype=torch.uint8)
    strong = torch.rand(4, 9, 84, 84) * 255
    agent.strong = lambda o: strong  # a fixed strong view
    action, target = torch.rand(4, 1) * 2 - 1, torch.randn(4, 1)
    h = agent.encoder(obs)
    loss, logs = agent.rl_loss(agent.masked(h), {"obs": obs, "action": action}, target)

    def td(x):
        q1, q2 = agent.critic(agent.encoder(x), action)
        return ((q1 - target) ** 2).mean() + ((q2 - target) ** 2).mean()

    torch.testing.assert_close(loss, 0.3 * td(obs) + 0.7 * td(strong))
    assert logs["critic_loss"] == pytest.approx(td(obs).item(), rel=1e-5)
    assert logs["svea_strong_loss"] == pytest.approx(td(strong).item(), rel=1e-5)
    with pytest.raises(ValueError, match="strong_augmentation"):
        SVEAAgent((9, 84, 84), (1,), SVEAConfig(strong_augmentation="mixup"))


def _cli(*args, check=True):
    result = subprocess.run([sys.executable, "-m", "dr2_lite", *args], capture_output=True, text=True, timeout=900)
    if check and result.returncode != 0:
        raise AssertionError(f"exit {result.returncode}\n{result.stdout}\n{result.stderr}")
    return result


def test_svea_dr2_ci_run_evaluated_under_distractions(tmp_path):
    run = tmp_path / "svea-dr2"
    _cli("train", "--agent", "svea", "--dr2", "--budget", "ci", "--task", TASK, "--env-steps", "1000",
         "--eval-every", "1000", "--batch-size", "16", "--shadow-size", "256", "--no-progress", "--out", str(run))
    train = pd.read_csv(run / "train.csv")
    assert {"svea_strong_loss", "rr_loss", "mask_mean"} <= set(train.columns)
    names = "clean,color_hard,video_hard_proxy"
    out = _cli("evaluate", str(run), "--distraction", names, "--episodes", "1", "--no-progress").stdout
    assert "distraction_eval.csv" in out
    rows = pd.read_csv(run / "distraction_eval.csv")
    assert list(rows["distraction"]) == names.split(",") and (rows["env_step"] == 1000).all()
    assert {"agent", "variant", "task", "seed", "episode_return", "eval_episodes", "budget"} <= set(rows.columns)
    _cli("evaluate", str(run), "--distraction", "color_hard", "--episodes", "1", "--no-progress")
    again = pd.read_csv(run / "distraction_eval.csv")  # the same evaluation replaces its row
    assert len(again) == 3
    assert again.set_index("distraction").loc["color_hard", "episode_return"] == pytest.approx(
        rows.set_index("distraction").loc["color_hard", "episode_return"])
    from dr2_lite.experiments import collect_runs
    from dr2_lite.results import load_results

    loaded = load_results(run, kind="distraction_eval")  # the loader of run folders reads them too
    assert sorted(loaded["distraction"]) == sorted(names.split(",")) and loaded["finished"].all()
    copied = collect_runs(run, tmp_path / "collected")  # and a committed copy keeps them
    assert (copied[0] / "distraction_eval.csv").read_bytes() == (run / "distraction_eval.csv").read_bytes()
    bad = _cli("evaluate", str(run), "--distraction", "video_hard", check=False)
    assert bad.returncode == 2 and "valid: clean, color_easy" in bad.stderr
    logs_only = tmp_path / "copy" / "svea-dr2"  # a committed-style copy: logs, no weights
    logs_only.mkdir(parents=True)
    for name in ("config.json", "eval.csv"):
        (logs_only / name).write_bytes((run / name).read_bytes())
    tree = _cli("evaluate", str(tmp_path), "--distraction", "clean", "--episodes", "1", "--no-progress")
    assert "skipped:" in tree.stderr and "no checkpoint/ and no policy.pt" in tree.stderr  # the copy, named
    alone = _cli("evaluate", str(logs_only), "--distraction", "clean", check=False)
    assert alone.returncode == 1 and "Traceback" not in alone.stderr  # one run asked for: refused in one line
    assert alone.stderr.strip().splitlines()[-1].startswith("dr2_lite: error:")


def test_representation_shifts_are_the_per_dim_moves_of_each_agent_under_each_distraction(monkeypatch):
    """Long format, one row per (agent, distraction, dim), each the formula of representation_shift on the
    pair paired_observations gives (here a hand-made pair: the distracted state is the clean one plus 1
    on dim 0 and 0.5 * the distraction's index on dim 1)."""
    import types

    import torch

    from dr2_lite import generalization

    clean = np.arange(12, dtype=np.float32).reshape(6, 2) ** 1.5  # six states, two dims
    names = ["color_easy", "video_hard_proxy"]

    def pair(agent, cfg, name, steps, seed):
        assert steps == 6 and seed == 3
        return clean, clean + np.array([1.0, 0.5 * names.index(name)], np.float32)

    monkeypatch.setattr(generalization, "paired_observations", pair)
    agent = types.SimpleNamespace(encoder=lambda x: torch.as_tensor(x), train_config=types.SimpleNamespace(resolved=lambda: None))
    table = generalization.representation_shifts({"dr2": agent}, steps=6, seed=3, distractions=names)
    assert table[["agent", "distraction", "dim"]].values.tolist() == [
        ["sac/dr2", "color_easy", 0], ["sac/dr2", "color_easy", 1], ["sac/dr2", "video_hard_proxy", 0],
        ["sac/dr2", "video_hard_proxy", 1]]
    std = clean.std(axis=0) + 1e-6
    assert table["shift"].tolist() == pytest.approx([1 / std[0], 0.0, 1 / std[0], 0.5 / std[1]], rel=1e-5)
