"""Test-time distractions for the DMC pixel tasks, after DMC-GB (Hansen & Wang 2021).

``DistractedEnv(env, name, seed)`` wraps a :class:`dr2_lite.dmc.DMCEnv` (a ``gymnasium.Wrapper``):

- ``color_easy`` / ``color_hard``: at every ``reset`` new colours for the floor grid (its two colours,
  ``rgb2 = rgb1 + 0.1`` as in DMC-GB), the skybox gradient's top colour and the agent's ``self`` material,
  each ``default + N(0, sigma^2)`` per channel clipped to [0, 1], sigma 0.1 (easy) or 0.2 (hard).
  DMC-GB ships 100 fixed pre-drawn sets per level instead and not the script that drew them; these
  sigmas are fitted to the spread of those sets (``docs/implementation-details.md``).
- ``video_easy_proxy`` / ``video_hard_proxy``: the skybox (easy) or the skybox and the floor (hard) are
  replaced by a moving texture, one frame per agent step. DMC-GB plays DAVIS videos there, which we cannot
  download; our "videos" pan a window across a texture image that ships inside an installed package
  (:func:`dr2_lite.images.image_pool`), 10 of them for easy and 100 for hard (DMC-GB's counts), one per
  episode in order.
  The pixels to replace come from MuJoCo's segmentation render (exact), where DMC-GB paints them green
  and chroma-keys them (so shadows and anti-aliased edges differ). ``proxy`` is in every name on purpose.

Only pixels change: the physics, the rewards and the initial states are the wrapped env's for the same
seed and actions (``tests/test_distractions.py``). ``reset(seed=s)`` also re-seeds the distraction's own
``RandomState``, so an evaluation episode seeded ``s`` always sees the same colours.

The images the videos pan across (and SVEA's overlay images) are ``images.py``'s: local textures and a few
photos from installed packages, nothing downloaded.
"""
from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np

from .dmc import DMCEnv
from .images import image_pool

COLOR_SIGMA = {"color_easy": 0.1, "color_hard": 0.2}
VIDEO_COUNT = {"video_easy_proxy": 10, "video_hard_proxy": 100}
DISTRACTIONS = (*COLOR_SIGMA, *VIDEO_COUNT)
CLEAN = "clean"
"""The ``distraction`` value of an undistracted evaluation."""
DEFAULT_SKYBOX_RGB = np.array([0.4, 0.6, 0.8])
DEFAULT_GRID_RGB1 = np.array([0.1, 0.2, 0.3])
DEFAULT_SELF_RGB = np.array([0.7, 0.5, 0.3])
"""DMC's defaults (``suite/common/skybox.xml``, ``materials.xml``), the centres of the colour draws."""
GRID_RGB2_OFFSET = 0.1


class UnknownDistractionError(ValueError):
    """A distraction name not in :data:`DISTRACTIONS`, or one asked of a task it cannot distract."""


def check_distraction(name: str) -> str:
    """``name`` if it is a distraction (or ``clean``), else an error listing the valid names."""
    if name != CLEAN and name not in DISTRACTIONS:
        raise UnknownDistractionError(f"unknown distraction {name!r}; valid: {CLEAN}, {', '.join(DISTRACTIONS)}")
    return name


class ProxyVideo:
    """A "video" made from one still image: a window of the observation's size panning across the
    image (wrapping at its edges) at a constant velocity, one frame per agent step."""

    def __init__(self, image: np.ndarray, velocity: tuple[float, float], start: tuple[int, int]):
        self.image, self.velocity, self.start = image, velocity, start

    def frame(self, t: int, size: int) -> np.ndarray:
        """Frame ``t`` as ``(3, size, size)`` uint8."""
        h, w = self.image.shape[:2]
        top = int(round(self.start[0] + self.velocity[0] * t))
        left = int(round(self.start[1] + self.velocity[1] * t))
        span = min(h, w) // 2  # the window covers half the image: the motion shows
        rows = (top + np.arange(size) * span // size) % h
        cols = (left + np.arange(size) * span // size) % w
        return np.ascontiguousarray(self.image[rows[:, None], cols[None, :]].transpose(2, 0, 1))


@functools.lru_cache(maxsize=4)
def proxy_videos(name: str) -> tuple[ProxyVideo, ...]:
    """The fixed videos of ``video_easy_proxy`` (10) or ``video_hard_proxy`` (100): video ``i`` pans image
    ``i mod N`` of the video pool with a speed and direction drawn from ``RandomState(i)``."""
    pool = image_pool("video")
    videos = []
    for i in range(VIDEO_COUNT[name]):
        rng = np.random.RandomState(i)
        angle, speed = rng.uniform(0, 2 * np.pi), rng.uniform(0.5, 2.0)  # pixels of the pool image per step
        start = (int(rng.randint(pool.shape[1])), int(rng.randint(pool.shape[2])))
        videos.append(ProxyVideo(pool[i % len(pool)], (speed * np.sin(angle), speed * np.cos(angle)), start))
    return tuple(videos)


# ---------------------------------------------------------------------------------------------- the wrapper
class DistractedEnv(gym.Wrapper):
    """A DMC pixel env seen under distraction ``name`` (module docstring); ``seed`` seeds its colour draws."""

    def __init__(self, env, name: str, seed: int = 0):
        check_distraction(name)
        if name == CLEAN:
            raise UnknownDistractionError(f"{CLEAN!r} is no distraction: use the env itself")
        if not isinstance(env.unwrapped, DMCEnv):
            raise UnknownDistractionError(f"distractions recolour or repaint a DMC pixel scene; "
                                          f"{getattr(env.unwrapped, 'name', env)!r} is not a DMC pixel task")
        super().__init__(env)
        self.name = name
        self._dmc = env.unwrapped
        self._rng = np.random.RandomState(seed)
        self._episodes, self._t = 0, 0
        physics = self._dmc._env.physics
        model = physics.model
        self._physics = physics
        self._tex = {n: model.name2id(n, "texture") for n in ("skybox", "grid")}
        if min(self._tex.values()) < 0:
            raise UnknownDistractionError(f"{self._dmc.name} has no 'skybox'/'grid' texture to recolour")
        self._tex_orig = {n: self._texture(i).copy() for n, i in self._tex.items()}
        self._self_mat = model.name2id("self", "material")
        grid_mat = model.name2id("grid", "material")
        self._floor_geoms = np.flatnonzero(model.geom_matid == grid_mat)
        self.colors: dict[str, np.ndarray] | None = None
        """The colour set of the current episode (``color_*``), for plots and tests."""
        self._video: ProxyVideo | None = None

    # dm_control keeps every texture in one flat array; a view of one texture as (H, W, C)
    def _texture(self, tex_id: int) -> np.ndarray:
        m = self._physics.model
        n = m.tex_height[tex_id] * m.tex_width[tex_id] * m.tex_nchannel[tex_id]
        flat = m.tex_data[m.tex_adr[tex_id]:m.tex_adr[tex_id] + n]
        return flat.reshape(m.tex_height[tex_id], m.tex_width[tex_id], m.tex_nchannel[tex_id])

    def _upload(self, tex_id: int) -> None:
        import mujoco

        p = self._physics
        with p.contexts.gl.make_current() as ctx:
            ctx.call(mujoco.mjr_uploadTexture, p.model.ptr, p.contexts.mujoco.ptr, tex_id)

    def _draw_colors(self) -> dict[str, np.ndarray]:
        sigma = COLOR_SIGMA[self.name]
        draw = lambda centre: np.clip(centre + self._rng.normal(0.0, sigma, 3), 0.0, 1.0)  # noqa: E731
        grid1 = draw(DEFAULT_GRID_RGB1)
        return {"grid_rgb1": grid1, "grid_rgb2": np.clip(grid1 + GRID_RGB2_OFFSET, 0.0, 1.0),
                "skybox_rgb": draw(DEFAULT_SKYBOX_RGB), "self_rgb": draw(DEFAULT_SELF_RGB)}

    def _apply_colors(self, colors: dict[str, np.ndarray]) -> None:
        # skybox: a gradient from rgb1 (top) to black, with white marks: scale each channel by new / old
        sky = self._tex_orig["skybox"].astype(np.float32)
        marks = (sky == 255).all(axis=-1)
        scaled = sky * (colors["skybox_rgb"] / DEFAULT_SKYBOX_RGB).astype(np.float32)
        scaled[marks] = 255.0
        self._texture(self._tex["skybox"])[...] = np.clip(np.rint(scaled), 0, 255).astype(np.uint8)
        # grid: two colours (rgb1 checks, rgb2 checks and edges): each pixel's place between them kept
        grid = self._tex_orig["grid"].astype(np.float32) / 255.0
        old1, old2 = DEFAULT_GRID_RGB1, DEFAULT_GRID_RGB1 + GRID_RGB2_OFFSET
        axis = (old2 - old1).astype(np.float32)
        share = np.clip(((grid - old1) @ axis) / float(axis @ axis), 0.0, 1.0)[..., None]
        new = colors["grid_rgb1"] + share * (colors["grid_rgb2"] - colors["grid_rgb1"])
        self._texture(self._tex["grid"])[...] = np.clip(np.rint(new * 255.0), 0, 255).astype(np.uint8)
        for tex_id in self._tex.values():
            self._upload(tex_id)
        self._physics.model.mat_rgba[self._self_mat, :3] = colors["self_rgb"]

    def replaced_pixels(self, size: int) -> np.ndarray:
        """``(size, size)`` bool: the pixels a video proxy paints over (skybox; + floor for ``hard``)."""
        seg = self._physics.render(size, size, camera_id=self._dmc.camera_id, segmentation=True)
        ids, types = seg[..., 0], seg[..., 1]
        mask = ids < 0  # nothing hit: the skybox
        if self.name == "video_hard_proxy" and len(self._floor_geoms):
            import mujoco

            mask |= (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(ids, self._floor_geoms)
        return mask

    def _paint(self, frame: np.ndarray) -> np.ndarray:
        """``frame (3, S, S)`` with the current video frame in the replaced pixels."""
        size = frame.shape[-1]
        mask = self.replaced_pixels(size)
        out = frame.copy()
        out[:, mask] = self._video.frame(self._t, size)[:, mask]
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.RandomState(seed)
        frame, info = self.env.reset(seed=seed, options=options)
        if self.name in COLOR_SIGMA:
            self.colors = self._draw_colors()
            self._apply_colors(self.colors)
            frame = self._dmc._render()  # the first frame again, in the new colours
        else:
            videos = proxy_videos(self.name)
            self._video, self._t = videos[self._episodes % len(videos)], 0
            frame = self._paint(frame)
        self._episodes += 1
        return frame, {**info, "distraction": self.name}

    def step(self, action):
        frame, reward, terminated, truncated, info = self.env.step(action)
        if self._video is not None:
            self._t += 1
            frame = self._paint(frame)
        return frame, reward, terminated, truncated, info

    def render(self):
        image = self.env.render()
        if self._video is None:
            return image
        return self._paint(np.ascontiguousarray(image.transpose(2, 0, 1))).transpose(1, 2, 0)

    # what the training loop and evaluation read from a DMC env
    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.env, name)
