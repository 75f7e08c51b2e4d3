"""Shapes and disparity planes of a synthetic scene, in left-view (scene) coordinates.

Every surface of a scene is a 2-D shape in the left image plus a disparity plane
``d(x, y) = a * x + g[y]`` (``g[y] = b * y + c`` for a true plane; a per-row table lets
integer-disparity scenes round it row by row). Pixel centres sit at integer coordinates.
Because stereo pairs are rectified, a right-view pixel ``x_r`` on row ``y`` sees the point
``x_l = x_r + d(x_l, y)`` of a surface, which has the closed form ``(x_r + g[y]) / (1 - a)``.
All functions are vectorised over numpy arrays of x (float) and y (int).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The largest |a| a plane may have: beyond it the right view would fold the surface (a -> 1).
MAX_X_SLOPE = 0.5


@dataclass(frozen=True)
class Plane:
    """Disparity ``d(x, y) = a * x + g[y]`` over the rows of the frame (``g`` has one entry per row)."""

    a: float
    g: np.ndarray  # float64, shape (H,)

    def __post_init__(self) -> None:
        if abs(self.a) > MAX_X_SLOPE:
            raise ValueError(f"plane x-slope {self.a} exceeds {MAX_X_SLOPE}")

    @classmethod
    def constant(cls, d: float, height: int) -> "Plane":
        """A fronto-parallel surface at disparity ``d``."""
        return cls(0.0, np.full(height, float(d)))

    def rounded(self) -> "Plane":
        """Integer disparity on every pixel: no x-slope, ``g`` rounded per row."""
        return Plane(0.0, np.round(self.g))

    def disparity(self, x_left: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.a * x_left + self.g[y]

    def left_x_from_right(self, x_right: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Left-view x of the surface point seen by right-view pixel ``x_right`` on row ``y``."""
        if self.a == 0.0:
            return x_right + self.g[y]
        return (x_right + self.g[y]) / (1.0 - self.a)


class Shape:
    """A region of the left image; ``contains`` works on float x and integer y arrays."""

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def bbox(self) -> tuple[float, float, float, float]:  # pragma: no cover - abstract
        """``(x0, x1, y0, y1)``: every contained point has ``x0 <= x <= x1`` and ``y0 <= y <= y1``."""
        raise NotImplementedError

    def translated(self, dx: float, dy: float) -> "Shape":  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class Everywhere(Shape):
    """The whole (infinite) plane: the sky layer behind everything."""

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.ones(np.broadcast(x, y).shape, dtype=bool)

    def bbox(self) -> tuple[float, float, float, float]:
        return (-np.inf, np.inf, -np.inf, np.inf)

    def translated(self, dx: float, dy: float) -> "Everywhere":
        return self


@dataclass(frozen=True)
class Rect(Shape):
    """Axis-aligned ``[x0, x1) x [y0, y1)``."""

    x0: float
    x1: float
    y0: float
    y1: float

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (x >= self.x0) & (x < self.x1) & (y >= self.y0) & (y < self.y1)

    def bbox(self) -> tuple[float, float, float, float]:
        return (self.x0, self.x1, self.y0, self.y1)

    def translated(self, dx: float, dy: float) -> "Rect":
        return Rect(self.x0 + dx, self.x1 + dx, self.y0 + dy, self.y1 + dy)


@dataclass(frozen=True)
class Ellipse(Shape):
    """Ellipse with centre ``(cx, cy)``, semi-axes ``rx, ry`` and rotation ``angle`` (radians)."""

    cx: float
    cy: float
    rx: float
    ry: float
    angle: float = 0.0

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        cos, sin = np.cos(self.angle), np.sin(self.angle)
        u = (x - self.cx) * cos + (y - self.cy) * sin
        v = -(x - self.cx) * sin + (y - self.cy) * cos
        return (u / self.rx) ** 2 + (v / self.ry) ** 2 <= 1.0

    def bbox(self) -> tuple[float, float, float, float]:
        cos, sin = np.cos(self.angle), np.sin(self.angle)
        half_w = float(np.hypot(self.rx * cos, self.ry * sin))
        half_h = float(np.hypot(self.rx * sin, self.ry * cos))
        return (self.cx - half_w, self.cx + half_w, self.cy - half_h, self.cy + half_h)

    def translated(self, dx: float, dy: float) -> "Ellipse":
        return Ellipse(self.cx + dx, self.cy + dy, self.rx, self.ry, self.angle)


@dataclass(frozen=True)
class Polygon(Shape):
    """Simple polygon (even-odd rule) with vertices ``points`` (N x 2, x then y)."""

    points: np.ndarray = field(repr=False)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        inside = np.zeros(x.shape, dtype=bool)
        px, py = self.points[:, 0], self.points[:, 1]
        for i in range(len(px)):
            x0, y0, x1, y1 = px[i - 1], py[i - 1], px[i], py[i]
            if y0 == y1:
                continue
            crosses = (y0 > y) != (y1 > y)
            x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            inside ^= crosses & (x < x_cross)
        return inside

    def bbox(self) -> tuple[float, float, float, float]:
        return (float(self.points[:, 0].min()), float(self.points[:, 0].max()),
                float(self.points[:, 1].min()), float(self.points[:, 1].max()))

    def translated(self, dx: float, dy: float) -> "Polygon":
        return Polygon(self.points + np.array([dx, dy]))


@dataclass(frozen=True)
class Profile(Shape):
    """Everything in ``[x0, x1)`` below a piecewise-linear top edge (skylines, ground, ego hood)."""

    x0: float
    x1: float
    knots_x: np.ndarray = field(repr=False)
    knots_y: np.ndarray = field(repr=False)

    def top(self, x: np.ndarray) -> np.ndarray:
        return np.interp(x, self.knots_x, self.knots_y)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (x >= self.x0) & (x < self.x1) & (y >= self.top(x))

    def bbox(self) -> tuple[float, float, float, float]:
        return (self.x0, self.x1, float(self.knots_y.min()), np.inf)

    def translated(self, dx: float, dy: float) -> "Profile":
        return Profile(self.x0 + dx, self.x1 + dx, self.knots_x + dx, self.knots_y + dy)
