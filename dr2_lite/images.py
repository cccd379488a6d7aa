"""The local images that SVEA's overlay augmentation and the test-time distractions' video proxies draw on
(``agents/svea.py``, ``distractions.py``): the image files of each split, found in installed packages, and
:func:`image_pool`, every image of a split loaded, resized and cached.

``image_pool("overlay")`` (SVEA's strong augmentation; DMC-GB uses Places365) and
``image_pool("video")`` (the video proxies; DMC-GB uses DAVIS) are disjoint sets of texture images from
``labmaze`` (installed with dm_control) plus, for the videos, dm_control's outdoor skybox and grass and
matplotlib's sample photograph: textures and a few photos, not scene photographs. Nothing is downloaded.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np


def _site_packages_dir(module: str) -> Path:
    import importlib

    return Path(importlib.import_module(module).__file__).parent


def image_files(split: str) -> list[Path]:
    """The image files of one split (``overlay`` or ``video``), sorted, from installed packages."""
    if split not in ("overlay", "video"):
        raise ValueError(f"split must be 'overlay' or 'video', got {split!r}")
    labmaze = _site_packages_dir("labmaze") / "assets"
    if split == "overlay":
        files = [p for d in ("style_01", "style_02", "style_03") for p in sorted((labmaze / d).glob("*.png"))]
    else:
        from .gl import ensure_backend

        ensure_backend()  # dm_control's import needs the GL backend chosen first
        outdoor = _site_packages_dir("dm_control") / "locomotion" / "arenas" / "assets" / "outdoor_natural"
        files = [p for d in ("style_04", "style_05", "sky_01", "sky_02", "sky_03")
                 for p in sorted((labmaze / d).glob("*.png"))]
        files += sorted(outdoor.glob("*.png"))
        files.append(_site_packages_dir("matplotlib") / "mpl-data" / "sample_data" / "grace_hopper.jpg")
    missing = [str(p) for p in files if not p.is_file()]
    if not files or missing:
        raise FileNotFoundError(f"the {split} images are missing from the installed packages: {missing or 'none found'}")
    return files


@functools.lru_cache(maxsize=4)
def image_pool(split: str, size: int = 168) -> np.ndarray:
    """Every image of ``split`` as RGB uint8, resized to ``(N, size, size, 3)`` (cached)."""
    import cv2

    images = []
    for path in image_files(split):
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"cannot read image {path}")
        images.append(cv2.resize(bgr, (size, size), interpolation=cv2.INTER_AREA)[..., ::-1])
    pool = np.stack(images)
    pool.setflags(write=False)
    return pool
