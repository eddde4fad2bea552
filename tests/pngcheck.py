"""Test-only checks of written PNG figures: size, non-blank content, drawn colours."""

from __future__ import annotations

from pathlib import Path

import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: save_png crops to the drawn artists: the image is figsize * dpi, a little smaller where a
#: margin was empty, a little larger where a two-line title or a long label sticks out.
SIZE_LOW, SIZE_HIGH = 0.80, 1.06
#: At least this share of pixels differs from the white background (axes, text, curves).
MIN_INK_FRACTION = 0.02
COLOUR_TOL = 0.02  # per channel, on the 0..1 scale (PNG stores 8 bits: 1/255 = 0.004)


def read_png(path) -> np.ndarray:
    """RGB(A) pixels of a PNG as floats in 0..1, shape (height, width, channels)."""
    from matplotlib.image import imread

    data = Path(path).read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    return imread(path)


def assert_png(path, figsize_in, dpi) -> np.ndarray:
    """Assert ``path`` is a PNG of about ``figsize_in * dpi`` pixels with non-blank content."""
    img = read_png(path)
    height, width = img.shape[:2]
    nominal_w, nominal_h = figsize_in[0] * dpi, figsize_in[1] * dpi
    assert SIZE_LOW * nominal_w <= width <= SIZE_HIGH * nominal_w, (path, width, nominal_w)
    assert SIZE_LOW * nominal_h <= height <= SIZE_HIGH * nominal_h, (path, height, nominal_h)
    ink = np.any(np.abs(img[..., :3] - 1.0) > 0.1, axis=-1).mean()
    assert ink > MIN_INK_FRACTION, (path, ink)
    return img


def colour_pixels(img: np.ndarray, colour) -> int:
    """Number of pixels drawn in ``colour`` (a matplotlib colour spec), within COLOUR_TOL."""
    from matplotlib.colors import to_rgb

    rgb = np.array(to_rgb(colour))
    return int(np.all(np.abs(img[..., :3] - rgb) <= COLOUR_TOL, axis=-1).sum())
