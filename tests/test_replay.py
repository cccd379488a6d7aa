"""Frame-deduplicated replay: stacks, n-step returns, sequences, ring overwrite, save/load."""
import numpy as np
import pytest

from dr2_lite.replay import PrioritizedReplayBuffer, ReplayBuffer


def frame(v):
    return np.full((1, 2, 2), v, np.uint8)


def fill(buf, episodes, length, terminal_last=False):
    """Episode e has frames 100*e + t (t = 0..length) and rewards t (as float)."""
    for e in range(episodes):
        buf.start_episode(frame(100 * e % 256))
        for t in range(length):
            last = t == length - 1
            buf.add(np.array([t], np.float32), float(t), frame((100 * e + t + 1) % 256),
                    terminal=terminal_last and last, episode_end=last)


def test_each_frame_stored_once():
    buf = ReplayBuffer(100, (1, 2, 2), (1,), frame_stack=3)
    fill(buf, 2, 10)
    assert buf.count == 22  # 2 episodes x (10 transitions + first frame)
    assert len(buf) == 20
    assert buf.frames.nbytes == 100 * 4  # one frame per slot, not per stacked observation


def test_stack_repeats_first_frame_and_next_obs_follows():
    buf = ReplayBuffer(100, (1, 2, 2), (1,), frame_stack=3)
    fill(buf, 1, 10)
    g = np.array([0, 1, 5])
    np.testing.assert_array_equal(buf._stack(g)[:, :, 0, 0], [[0, 0, 0], [0, 0, 1], [3, 4, 5]])
    batch = buf.sample(64)
    obs, nxt = batch["obs"].numpy()[:, :, 0, 0], batch["next_obs"].numpy()[:, :, 0, 0]
    t = batch["action"].numpy()[:, 0].astype(int)
    np.testing.assert_array_equal(obs[:, -1], t)
    np.testing.assert_array_equal(nxt[:, -1], t + 1)
    np.testing.assert_array_equal(nxt[:, :-1], obs[:, 1:])
    np.testing.assert_array_equal(batch["reward"].numpy()[:, 0], t)
    np.testing.assert_allclose(batch["discount"].numpy(), 0.99)


def test_n_step_returns_cut_at_episode_end():
    buf = ReplayBuffer(100, (1, 2, 2), (1,), frame_stack=1)
    fill(buf, 1, 5, terminal_last=True)
    batch = buf.sample(200, n_step=3, gamma=0.5)
    t = batch["action"].numpy()[:, 0].astype(int)
    for ti, r, d, nxt in zip(t, batch["reward"].numpy()[:, 0], batch["discount"].numpy()[:, 0],
                             batch["next_obs"].numpy()[:, 0, 0, 0]):
        n = min(3, 5 - ti)
        assert r == pytest.approx(sum(0.5 ** k * (ti + k) for k in range(n)))
        assert nxt == ti + n
        assert d == pytest.approx(0.0 if ti + n == 5 else 0.5 ** n)  # terminal at the end: no bootstrap
    assert set(t) == set(range(5))


def test_open_episode_needs_full_n_step():
    buf = ReplayBuffer(100, (1, 2, 2), (1,), frame_stack=1)
    buf.start_episode(frame(0))
    for t in range(6):
        buf.add(np.array([t], np.float32), 1.0, frame(t + 1))
    t = buf.sample(300, n_step=3)["action"].numpy()[:, 0]
    assert t.max() <= 3  # slots 4, 5 cannot reach 3 steps ahead yet


def test_sequences_stay_inside_one_episode():
    buf = ReplayBuffer(200, (1, 2, 2), (1,), frame_stack=2)
    fill(buf, 3, 8)
    seq = buf.sample_sequences(50, length=4)
    assert seq["obs"].shape == (50, 5, 2, 2, 2)
    newest = seq["obs"].numpy()[:, :, -1, 0, 0].astype(int)
    np.testing.assert_array_equal(np.diff(newest, axis=1), 1)  # consecutive frames, never across episodes
    np.testing.assert_array_equal(np.diff(seq["action"].numpy()[:, :, 0], axis=1), 1)
    with pytest.raises(ValueError):
        buf.sample_sequences(4, length=20)


def test_ring_overwrite_keeps_valid_stacks():
    buf = ReplayBuffer(16, (1, 2, 2), (1,), frame_stack=3)
    fill(buf, 5, 6)  # 35 slots through a 16-slot ring
    batch = buf.sample(300)
    obs = batch["obs"].numpy()[:, :, 0, 0].astype(int)
    t = batch["action"].numpy()[:, 0].astype(int)
    base = obs[:, -1] - t  # 100 * e (mod 256) for the sample's episode
    expected = base[:, None] + np.maximum(t[:, None] - np.array([2, 1, 0]), 0)
    np.testing.assert_array_equal(obs, expected % 256)


def test_save_load_round_trip(tmp_path):
    buf = ReplayBuffer(50, (1, 2, 2), (1,), frame_stack=3, seed=7)
    fill(buf, 2, 7)
    buf.save(tmp_path / "r.npz")
    other = ReplayBuffer(50, (1, 2, 2), (1,), frame_stack=3, seed=99)
    other.load(tmp_path / "r.npz")
    a, b = buf.sample(8), other.sample(8)
    for k in a:
        np.testing.assert_array_equal(a[k].numpy(), b[k].numpy())
    assert other.count == buf.count


def test_add_before_start_is_an_error():
    with pytest.raises(RuntimeError, match="start_episode"):
        ReplayBuffer(10, (1, 2, 2), (1,)).add(np.zeros(1), 0.0, frame(0))


# ------------------------------------------------------------------ prioritised replay
def per(capacity=50, **kwargs):
    return PrioritizedReplayBuffer(capacity, (1, 2, 2), (1,), frame_stack=1, seed=3, **kwargs)


def test_prioritised_sampling_is_proportional_to_priority_to_the_alpha():
    buf = per(alpha=0.5)
    fill(buf, 1, 4)  # transitions at slots 0..3 (slot 4 holds the last frame and no action)
    buf.update_priorities([0, 1, 2, 3], [1.0, 4.0, 9.0, 0.0])
    g, prob = buf.probabilities()
    expected = np.append(np.sqrt(np.array([1.0, 4.0, 9.0, 0.0]) + buf.eps), 0.0)  # slot 4 cannot start a window
    np.testing.assert_allclose(prob, expected / expected.sum())
    drawn = np.concatenate([buf.sample(500)["index"].numpy() for _ in range(40)])
    share = np.bincount(drawn, minlength=5) / drawn.size
    np.testing.assert_allclose(share[:3], [1 / 6, 2 / 6, 3 / 6], atol=0.01)
    assert share[3] < 1e-3 and share[4] == 0


def test_importance_weights_and_beta_annealing():
    buf = per(alpha=1.0, beta0=0.4, beta_steps=10)
    fill(buf, 1, 4)  # 5 slots written: beta = 0.4 + 0.6 * 5 / 10
    assert buf.beta == pytest.approx(0.7)
    buf.update_priorities([0, 1, 2, 3], [1.0, 1.0, 2.0, 4.0])
    batch = buf.sample(64)
    prob = np.array([1.0, 1.0, 2.0, 4.0]) / 8
    w = (4 * prob) ** -0.7
    np.testing.assert_allclose(batch["weights"].numpy()[:, 0], w[batch["index"].numpy()] / w[batch["index"].numpy()].max(), rtol=1e-6)
    assert batch["weights"].shape == (64, 1) and float(batch["weights"].max()) == 1.0
    fill(buf, 1, 10)
    assert buf.beta == 1.0  # annealed after beta_steps slots


def test_new_transitions_get_the_largest_priority_seen():
    buf = per()
    fill(buf, 1, 3)
    buf.update_priorities([0, 1], [5.0, 0.5])
    assert buf.max_priority == pytest.approx(5.0 + buf.eps)
    fill(buf, 1, 2)  # slots 4, 5, 6
    assert buf.priority[4] == buf.priority[5] == pytest.approx(5.0 + buf.eps)
    assert buf.priority[1] == pytest.approx(0.5 + buf.eps) and buf.priority[2] == 1.0  # never updated
    with pytest.raises(ValueError, match="shape"):
        buf.update_priorities([0, 1], [1.0])


def test_overwritten_slots_keep_their_new_priority():
    buf = per(capacity=8)
    fill(buf, 1, 6)
    index = buf.sample(4)["index"].numpy()
    fill(buf, 1, 6)  # the ring has moved past the drawn slots
    before = buf.priority.copy()
    buf.update_priorities(index, np.full(4, 100.0))
    np.testing.assert_array_equal(buf.priority, before)


def test_prioritised_state_resumes_exactly(tmp_path):
    buf = per(beta_steps=40)
    fill(buf, 2, 7)
    b = buf.sample(8)
    buf.update_priorities(b["index"].numpy(), np.arange(8.0))
    buf.save(tmp_path / "r.npz")
    other = per(beta_steps=40)
    other.load(tmp_path / "r.npz")
    assert other.max_priority == buf.max_priority and other.beta == buf.beta
    np.testing.assert_array_equal(other.priority, buf.priority)
    a, c = buf.sample(16), other.sample(16)
    for k in a:
        np.testing.assert_array_equal(a[k].numpy(), c[k].numpy())
    uniform = ReplayBuffer(50, (1, 2, 2), (1,), frame_stack=1)
    fill(uniform, 1, 3)
    uniform.save(tmp_path / "u.npz")
    with pytest.raises(ValueError, match="no priorities"):
        per().load(tmp_path / "u.npz")


def test_prioritised_sequences_stay_uniform_and_valid():
    buf = per()
    fill(buf, 3, 6)
    seq = buf.sample_sequences(32, 3)
    assert seq["obs"].shape == (32, 4, 1, 2, 2)
    with pytest.raises(ValueError, match="alpha"):
        per(alpha=-1)
