"""Every plot function draws from tiny data and returns (fig, ax-or-axes) without error."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from dr2_lite import analysis, lab_plots, plots  # noqa: E402


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def test_analysis_plots_return_figure_and_axes():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(20, 7))
    fig, axes = plots.embedding_images({"a": analysis.embedding_image(z), "b": analysis.embedding_image(z * 2)})
    assert len(axes) == 2 and axes[0].get_title() == "a"
    fig, axes = plots.correlation_heatmaps({"c": analysis.correlation_matrix(z)})
    assert len(axes) == 1
    df = pd.DataFrame({"agent": ["x"] * 3, "ratio": [0.0, 0.5, 0.5], "episode_return": [1.0, 2.0, 0.5]})
    fig, ax = plots.masked_evaluation_scatter(df)
    assert len(ax.collections) == 1 and len(ax.lines) == 1  # the masked points and the unmasked line
    assert len(ax.collections[0].get_offsets()) == 2 and not ax.patches  # one unmasked evaluation: no band
    banded = pd.concat([df, pd.DataFrame({"agent": ["x"], "ratio": [0.0], "episode_return": [1.5]})])
    fig, ax = plots.masked_evaluation_scatter(banded)
    assert len(ax.patches) == 1 and ax.patches[0].get_y() == 1.0 and ax.patches[0].get_height() == 0.5
    logs = pd.DataFrame({"env_step": [1, 2], "critic_loss": [1.0, 0.5], "mask_mean": [0.5, 0.4]})
    fig, axes = plots.training_logs(logs, ["critic_loss", "mask_mean", "not_logged"])
    assert len(axes) == 2
    fig, ax = plots.mask_weights_bar(np.array([0.2, 0.9, 0.5]), title="m")
    assert [p.get_height() for p in ax.patches] == pytest.approx([0.2, 0.5, 0.9])
    fig, ax = plots.mask_trajectories(rng.random((5, 4)), {"good": [0, 1], "bad": [2, 3]})
    assert len(ax.lines) == 4
    frames = rng.integers(0, 255, (2, 9, 84, 84), dtype=np.uint8)
    fig, axes = plots.grad_cam_grid(frames, {"sac": [np.zeros((84, 84)), np.ones((84, 84))]})
    assert axes.shape == (2, 2)


def test_learning_curves_never_average_across_tasks():
    evals = pd.DataFrame({"task": ["a"] * 4 + ["b"] * 4, "variant": ["base", "dr2"] * 4, "seed": 1,
                          "env_step": [0, 0, 10, 10] * 2, "episode_return": [1.0, 2.0, 3.0, 4.0, 100, 200, 300, 400]})
    with pytest.raises(ValueError, match="learning_curves_by_task"):
        plots.learning_curves(evals)
    fig, axes = plots.learning_curves_by_task(evals, floors={"b": 50.0})
    assert [ax.get_title() for ax in axes] == ["a", "b"]
    # panel b: the two variants' curves (its own returns, not a mean with a) and the floor
    ys = [tuple(line.get_ydata()) for line in axes[1].lines]
    assert (100, 300) in ys and (200, 400) in ys and (50.0, 50.0) in ys


def test_a_long_title_over_the_panels_is_wrapped_inside_the_figure():
    evals = pd.DataFrame({"task": "a", "variant": "base", "seed": 1, "env_step": [0, 10], "episode_return": [1.0, 2.0]})
    title = "playvirtual_atari_cpu, KungFuMaster, small (100k frames), seed 1, and then some more words"
    fig, _ = plots.learning_curves_by_task(evals, title=title)
    fig.canvas.draw()
    box = fig._suptitle.get_window_extent()
    assert box.x0 >= 0 and box.x1 <= fig.bbox.x1 and fig._suptitle.get_text().replace("\n", " ") == title


def test_plot_functions_leave_the_callers_matplotlib_settings_as_they_were():
    plt.style.use("classic")  # anything but seaborn's theme, so that a leak would show
    try:
        before = dict(plt.rcParams)
        z = np.random.default_rng(0).normal(size=(20, 4))
        fig, ax = plots.mask_weights_bar(np.array([0.2, 0.9]))
        plots.correlation_heatmaps({"c": analysis.correlation_matrix(z)})
        plots.learning_curves(pd.DataFrame({"env_step": [0, 1], "episode_return": [0.0, 1.0], "variant": "base",
                                            "seed": 1}))
        after = dict(plt.rcParams)
        assert {k: v for k, v in after.items() if before.get(k) != v} == {}
        assert ax.xaxis.get_gridlines()[0].get_visible()  # the plot itself was drawn in the whitegrid theme
    finally:
        plt.style.use("default")


def test_rliable_plots_draw_the_intervals_and_profiles_they_are_given():
    points = {"a": np.array([0.3, 0.5]), "b": np.array([0.6, 0.4])}
    intervals = {"a": np.array([[0.2, 0.4], [0.4, 0.6]]), "b": np.array([[0.5, 0.3], [0.7, 0.5]])}
    fig, axes = plots.aggregate_intervals(points, intervals, ["IQM", "Mean"])
    assert [ax.get_title() for ax in axes] == ["IQM", "Mean"]
    bars = sorted((p.get_x(), p.get_x() + p.get_width()) for p in axes[1].patches)
    assert bars == [pytest.approx((0.3, 0.5)), pytest.approx((0.4, 0.6))]  # each method's Mean interval
    with pytest.raises(ValueError, match="3 metric names"):
        plots.aggregate_intervals(points, intervals, ["IQM", "Mean", "Median"])
    taus = np.array([0.0, 0.5, 1.0])
    profiles = {"a": np.array([1.0, 0.5, 0.0])}
    fig, ax = plots.performance_profiles(profiles, taus, {"a": np.array([[1.0, 0.4, 0.0], [1.0, 0.6, 0.1]])})
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), [1.0, 0.5, 0.0])
    assert len(ax.collections) == 1  # the bootstrap band
    with pytest.raises(ValueError, match="one value per tau"):
        plots.performance_profiles({"a": np.ones(2)}, taus)


def test_distraction_plots():
    frames = {"clean": np.zeros((9, 84, 84), np.uint8), "color_hard": np.full((3, 84, 84), 200, np.uint8)}
    fig, axes = plots.frames_side_by_side(frames)
    assert [ax.get_title() for ax in axes] == ["clean", "color_hard"]
    assert axes[1].images[0].get_array().shape == (84, 84, 3)
    df = pd.DataFrame({"variant": ["base", "base", "dr2", "dr2", "base"],
                       "distraction": ["clean", "color_hard", "clean", "color_hard", "clean"],
                       "episode_return": [100.0, 50.0, 120.0, 90.0, 200.0]})
    fig, ax = plots.distraction_returns(df)
    heights = [p.get_height() for p in ax.patches]
    assert heights == pytest.approx([150.0, 50.0, 120.0, 90.0])  # base: mean of its two clean seeds


def test_mask_ratios_draws_each_seed_and_each_kinds_interval_in_its_panel():
    from dr2_lite.lab_analysis import ratio_intervals

    rows = [{"lab": lab, "method": "dr2", "seed": s, "kind": k, "ratio": r}
            for lab, kinds in (("new", ("flaky", "heavy")), ("current", ("spurious",)))
            for s in (1, 2, 3) for k, r in [("state", 1.0)] + [(k, 0.8 + 0.05 * s) for k in kinds]]
    per_seed = pd.DataFrame(rows)
    intervals = pd.concat([ratio_intervals(g).assign(lab=lab) for lab, g in per_seed.groupby("lab", sort=False)])
    fig, axes = lab_plots.mask_ratios(per_seed, intervals)
    assert [ax.get_title() for ax in axes] == ["new", "current"]
    assert [t.get_text() for t in axes[0].get_xticklabels()] == ["flaky/state", "heavy/state"]
    dots = [c.get_offsets()[:, 1].tolist() for c in axes[0].collections if type(c).__name__ == "PathCollection"]
    assert dots == [pytest.approx([0.85, 0.9, 0.95])] * 2  # one dot per seed, at its ratio, for each kind
    assert axes[1].lines[-1].get_ydata()[0] == 1.0  # the line at 1


def test_grad_shares_draws_a_line_per_run_from_its_updated_rows():
    logs = {"sac": pd.DataFrame({"env_step": [1000, 2000, 4000], "grad_rr_share": [np.nan, 0.05, 0.04],
                                 "grad_cos": [np.nan, -0.1, 0.0]}),
            "drq_eps": pd.DataFrame({"env_step": [4000, 20000], "grad_rr_share": [0.5, 0.3], "grad_cos": [0.2, 0.1]})}
    fig, axes = plots.grad_shares(logs)
    assert [line.get_label() for line in axes[0].lines] == ["sac", "drq_eps"]
    assert axes[0].lines[0].get_xdata().tolist() == [0.5, 1.0] and axes[0].get_yscale() == "log"
    assert axes[1].lines[1].get_ydata().tolist() == [0.2, 0.1]
