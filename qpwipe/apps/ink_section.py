"""The scenario's ``[ink]`` table: what is written on the board, as the cells of one mask.

One :class:`InkConfig` says which shape carries ink, in the board frame (origin at the board's
centre, x and y along its edges, [m]), and the side of the grid's cells:

* ``shape = "annulus"`` (the default, with no other key): the annulus the seed's circle sweeps
  (:func:`qpwipe.motion.ink.default_ink`), or ``center_m``, ``r_inner_m``, ``r_outer_m``;
* ``shape = "rectangle"``: ``center_m``, ``size_m`` and ``angle_rad`` (default 0);
* ``shape = "polygons"``: ``polygons``, a list of polygons, each a list of ``[x, y]``;
* ``shape = "image"``: ``image`` (a PNG; a relative path is relative to the scenario file),
  ``size_m`` (its width and height on the board), ``origin_m`` (where its centre lies,
  default the board's centre) and ``threshold`` (the luminance below which a pixel is ink,
  default 0.5).

``shape`` may be left out: ``image``, ``polygons`` or ``size_m`` given name the image, the
polygons or the rectangle. :func:`ink_mask` rasterises the shape (:mod:`qpwipe.motion.ink`);
the simulator's ink grid and the coverage planner both take that one mask
(:func:`scene_with_ink`), so they count the same cells.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpwipe.backends.mujoco.config import SceneConfig
from qpwipe.errors import QpwipeValueError
from qpwipe.motion.ink import (
    InkAnnulus,
    InkImage,
    InkMask,
    InkPolygons,
    InkRectangle,
    InkShape,
    default_ink,
)

__all__ = ["INK_SHAPES", "InkConfig", "ink_mask", "ink_shape", "resolve_image", "scene_with_ink"]

INK_SHAPES = ("annulus", "rectangle", "polygons", "image")

_KEYS = {
    "annulus": ("center_m", "r_inner_m", "r_outer_m"),
    "rectangle": ("center_m", "size_m", "angle_rad"),
    "polygons": ("polygons",),
    "image": ("image", "size_m", "origin_m", "threshold"),
}
_REQUIRED = {"annulus": (), "rectangle": ("center_m", "size_m"), "polygons": ("polygons",),
             "image": ("image", "size_m")}
_SHAPE_KEYS = ("center_m", "size_m", "angle_rad", "r_inner_m", "r_outer_m", "polygons", "image",
               "origin_m", "threshold")


@dataclass(frozen=True, slots=True)
class InkConfig:
    """The ``[ink]`` table (see the module docstring); keys a shape does not use stay None.

    Attributes:
        shape: One of :data:`INK_SHAPES`, or None: the shape the keys given name (the
            annulus when none is).
        cell_m: Side of the ink grid's cells [m].
        center_m: A rectangle's or annulus's centre, board frame [m].
        size_m: A rectangle's sides (along its own axes) or an image's width and height [m].
        angle_rad: A rectangle's rotation from board x [rad].
        r_inner_m, r_outer_m: An annulus's radii [m] (both, or neither: the default's).
        polygons: Polygons, each ``((x, y), ...)`` board frame [m], at least 3 vertices.
        image: The image file (absolute once read from a scenario file).
        origin_m: Board point of the image's centre [m].
        threshold: Luminance in (0, 1] below which a pixel is ink.
    """

    shape: str | None = None
    cell_m: float = 0.005
    center_m: tuple[float, float] | None = None
    size_m: tuple[float, float] | None = None
    angle_rad: float | None = None
    r_inner_m: float | None = None
    r_outer_m: float | None = None
    polygons: tuple[tuple[tuple[float, float], ...], ...] | None = None
    image: str | None = None
    origin_m: tuple[float, float] | None = None
    threshold: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.cell_m, bool) or not isinstance(self.cell_m, int | float) or not (
                math.isfinite(self.cell_m) and self.cell_m > 0.0):
            raise QpwipeValueError(f"cell_m must be a number > 0 [m], got {self.cell_m!r}")
        object.__setattr__(self, "cell_m", float(self.cell_m))
        if self.shape is not None and self.shape not in INK_SHAPES:
            raise QpwipeValueError(f"shape must be one of {INK_SHAPES}, got {self.shape!r}")
        shape = self.kind
        unused = [key for key in _SHAPE_KEYS
                  if getattr(self, key) is not None and key not in _KEYS[shape]]
        if unused:
            raise QpwipeValueError(
                f"{', '.join(unused)}: not a key of the {shape} (its keys: "
                f"{', '.join(_KEYS[shape])})"
            )
        missing = [key for key in _REQUIRED[shape] if getattr(self, key) is None]
        if missing:
            raise QpwipeValueError(f"the {shape} needs {', '.join(missing)}")
        if shape == "annulus" and (self.r_inner_m is None) != (self.r_outer_m is None):
            raise QpwipeValueError("the annulus needs both r_inner_m and r_outer_m, or neither")
        if self.image is not None:
            if not isinstance(self.image, str) or not self.image:
                raise QpwipeValueError(f"image must be a file path, got {self.image!r}")
            object.__setattr__(self, "image", str(Path(self.image).expanduser().resolve()))

    @property
    def kind(self) -> str:
        """The shape: :attr:`shape`, or the one the keys given name."""
        if self.shape is not None:
            return self.shape
        if self.image is not None:
            return "image"
        if self.polygons is not None:
            return "polygons"
        if self.size_m is not None:
            return "rectangle"
        return "annulus"


def ink_shape(config: InkConfig, pad_radius_m: float) -> InkShape:
    """The shape ``config`` describes (the default annulus is the one a pad of
    ``pad_radius_m`` [m] sweeps along the seed's circle).

    Raises:
        QpwipeValueError: a bad value of the shape, or an image that cannot be read.
    """
    kind = config.kind
    if kind == "rectangle":
        return InkRectangle(config.center_m, config.size_m, config.angle_rad or 0.0)
    if kind == "polygons":
        return InkPolygons(config.polygons)
    if kind == "image":
        origin = config.origin_m if config.origin_m is not None else (0.0, 0.0)
        threshold = config.threshold if config.threshold is not None else 0.5
        return InkImage(str(config.image), config.size_m, origin, threshold)
    if config.r_outer_m is None:
        base = default_ink(pad_radius_m)
        if config.center_m is None:
            return base
        return InkAnnulus(config.center_m, base.r_inner, base.r_outer)
    center = config.center_m if config.center_m is not None else (0.0, 0.0)
    return InkAnnulus(center, float(config.r_inner_m or 0.0), config.r_outer_m)


def ink_mask(config: InkConfig, pad_radius_m: float) -> InkMask:
    """The inked cells of ``config``, :attr:`InkConfig.cell_m` on a side, on the grid that
    covers the shape from its lower-left corner (:meth:`InkShape.rasterize`).

    Raises:
        QpwipeValueError: as :func:`ink_shape`, or a shape that inks no cell centre.
    """
    mask = ink_shape(config, pad_radius_m).rasterize(config.cell_m)
    if mask.n_cells == 0:
        raise QpwipeValueError(
            f"the {config.kind} inks no cell centre of {config.cell_m} m cells (too small, or "
            "an image with no pixel darker than the threshold)"
        )
    return mask


def scene_with_ink(scene: SceneConfig, mask: InkMask) -> SceneConfig:
    """``scene`` with ``mask`` as its ink (:attr:`SceneConfig.ink_mask`), its cell side too.

    Raises:
        QpwipeValueError: the mask's cells leave the board.
    """
    return dataclasses.replace(scene, ink_mask=mask, ink_area=None, ink_cell_m=mask.cell_m)


def resolve_image(values: dict[str, Any], base_dir: Path) -> dict[str, Any]:
    """The ``[ink]`` table with a relative ``image`` path made relative to ``base_dir`` (the
    scenario file's folder)."""
    image = values.get("image")
    if isinstance(image, str) and image and not Path(image).expanduser().is_absolute():
        return {**values, "image": str(base_dir / image)}
    return values
