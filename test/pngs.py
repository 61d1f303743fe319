# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Figure checks of the tests: a file is a PNG that decodes whole, of the expected pixel size.

A truncated or empty file, another format or a figure of another size fails; ``st_size > 0``
would pass all of them.  Pillow is read directly (matplotlib depends on it).
"""

from __future__ import annotations

import os

from PIL import Image

__all__ = ['RESPONSE', 'WIDE', 'BODE', 'grid', 'assert_png']

#: ``plots.plot_response``: 8 x 7 in at 110 dpi, (width, height) in pixels.
RESPONSE = (880, 770)
#: ``plots.plot_velocity_overlay``, ``plots.plot_convergence`` and the HIL overlay: 8 x 4.5 in
#: at 110 dpi.
WIDE = (880, 495)
#: ``plots.plot_margins``: 8 x 6 in at 110 dpi.
BODE = (880, 660)


def grid(panels: int) -> tuple[int, int]:
    """Return the pixel size of ``plots.plot_convergence_grid`` with ``panels`` panels."""
    rows = (panels + 1) // 2 if panels > 1 else 1
    return 1100, 320 * rows


def assert_png(path: str | os.PathLike, size: tuple[int, int]) -> None:
    """Fail unless ``path`` is a PNG whose every pixel decodes, ``size`` = (width, height)."""
    with Image.open(path) as image:
        assert image.format == 'PNG', f'{path}: {image.format}, not a PNG'
        assert image.size == size, f'{path}: {image.size[0]}x{image.size[1]} px, not ' \
            f'{size[0]}x{size[1]}'
        image.load()  # decodes every row: a truncated file raises here
