"""A small supersampling software rasteriser for the MP4 renderer, compiled with numba.

Every drawing call takes a whole batch of primitives (all grid pieces, all mannequin triangles,
the stick figure's bones and joints in depth order), so a frame costs a handful of calls instead
of thousands of PIL calls. The canvas is a ``(height, width)`` ``uint32`` array of packed colours
``r | g << 8 | b << 16`` at the supersampled size; :func:`reduce_rgb` box-filters it to the output
size and :func:`rgb_to_yuv420` converts a frame to the planar YUV 4:2:0 that H.264 stores.

Pixel conventions are those of ``PIL.ImageDraw``, which drew these frames before, so the picture
matches within a supersampled pixel along edges (tests/test_export.py checks it against frames
drawn by the PIL renderer):

* pixel ``(x, y)`` is the integer point ``(x, y)``; polygon vertices are truncated toward zero
  and every row is filled inclusively between the rounded crossings of its edges;
* a line of width ``w > 1`` is a filled quadrilateral around the segment between its end points
  truncated toward zero, its sides ``(w - 1) / 2`` pixels away (rounded up on one side, down on
  the other, like PIL); a line of width 1 is a Bresenham line with both end points;
* an ellipse in the box ``x0, y0, x1, y1`` (truncated toward zero) covers the integer points
  inside the ellipse through the box's pixels (semi-axes ``(x1 - x0) / 2 + 0.4`` and
  ``(y1 - y0) / 2 + 0.4`` pixels); an outline of width ``w`` is that minus the ellipse of the
  box shrunk by ``w``.

All kernels clip to the canvas and release the GIL.
"""

from __future__ import annotations

import os

import numpy as np

from justlmd.lmd_dataset.core.music import default_numba_cache_dir

# A writable cache keeps the compiled kernels across runs (first compile: a few seconds).
os.environ.setdefault("NUMBA_CACHE_DIR", default_numba_cache_dir())

from numba import njit  # noqa: E402

__all__ = [
    "pack_rgb",
    "fill_background",
    "fill_polygons",
    "draw_lines",
    "draw_items",
    "draw_rings",
    "reduce_rgb",
    "rgb_to_yuv420",
    "reduce_rgb_yuv420",
    "blend_mask",
    "blend_rgba",
    "draw_grid",
    "mannequin_triangles",
    "LINE",
    "ELLIPSE",
    "ELLIPSE_OUTLINE",
]

#: ``draw_items`` kinds: a line ``(x0, y0, x1, y1)``, a filled ellipse in the box
#: ``(x0, y0, x1, y1)``, and an ellipse outline of the item's width.
LINE, ELLIPSE, ELLIPSE_OUTLINE = 0, 1, 2

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
_BIG = 1.0e8  # pixel coordinates are clamped to +-_BIG before conversion to integers


def pack_rgb(colours: np.ndarray) -> np.ndarray:
    """RGB colours (N, 3), 0-255, as packed ``uint32`` canvas values ``r | g << 8 | b << 16``."""
    c = np.asarray(colours, dtype=np.int64).reshape(-1, 3) & 0xFF
    return (c[:, 0] | (c[:, 1] << 8) | (c[:, 2] << 16)).astype(np.uint32)


@njit(**_JIT)
def _to_int(v: float) -> int:
    """Truncate toward zero (C's cast), after clamping to a safe range."""
    if v > _BIG:
        v = _BIG
    elif v < -_BIG:
        v = -_BIG
    return int(v)


@njit(**_JIT)
def _round_half_away(v: float) -> int:
    if v > _BIG:
        v = _BIG
    elif v < -_BIG:
        v = -_BIG
    if v >= 0.0:
        return int(np.floor(v + 0.5))
    return -int(np.floor(-v + 0.5))


@njit(**_JIT)
def _round_half_toward(v: float) -> int:
    if v > _BIG:
        v = _BIG
    elif v < -_BIG:
        v = -_BIG
    if v >= 0.0:
        return int(np.ceil(v - 0.5))
    return -int(np.ceil(-v - 0.5))


@njit(**_JIT)
def _hline(canvas, y, x0, x1, colour, mask, mx, my):
    """Fill row ``y`` from ``x0`` to ``x1`` inclusive; with a mask, only where ``mask[y-my, x-mx]``."""
    h, w = canvas.shape
    if y < 0 or y >= h:
        return
    if x0 < 0:
        x0 = 0
    if x1 > w - 1:
        x1 = w - 1
    if mask.shape[0] == 0:
        for x in range(x0, x1 + 1):
            canvas[y, x] = colour
        return
    yy = y - my
    if yy < 0 or yy >= mask.shape[0]:
        return
    for x in range(x0, x1 + 1):
        xx = x - mx
        if 0 <= xx < mask.shape[1] and mask[yy, xx]:
            canvas[y, x] = colour


@njit(**_JIT)
def _span(canvas, y, x0, x1, colour):
    """Fill row ``y`` from ``x0`` to ``x1`` inclusive, clipped to the canvas (no mask)."""
    h, w = canvas.shape
    if y < 0 or y >= h:
        return
    x0 = max(x0, 0)
    x1 = min(x1, w - 1)
    for x in range(x0, x1 + 1):
        canvas[y, x] = colour


@njit(**_JIT)
def _edge_x(x0, y0, slope, y):
    """x of an edge from (x0, y0) at row ``y``, in float32 like PIL's polygon filler."""
    return np.float32(np.float32(y - y0) * slope) + np.float32(x0)


@njit(**_JIT)
def _edges(px, py, n, slope):
    """Each edge's x step per row (float32, like PIL's polygon filler; 0 for flat edges)."""
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        dy = py[j] - py[i]
        slope[i] = np.float32(px[j] - px[i]) / np.float32(dy) if dy != 0 else np.float32(0.0)


@njit(**_JIT)
def _row_span(px, py, n, slope, y):
    """Inclusive x range of row ``y`` inside the convex polygon ``px, py`` (empty when lo > hi)."""
    lo, hi = np.inf, -np.inf
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        y0, y1 = py[i], py[j]
        if y0 == y1:
            if y == y0:
                lo = min(lo, min(px[i], px[j]))
                hi = max(hi, max(px[i], px[j]))
            continue
        if y < min(y0, y1) or y > max(y0, y1):
            continue
        x = _edge_x(px[i], y0, slope[i], y)
        lo = min(lo, x)
        hi = max(hi, x)
    if lo > hi:
        return 1, 0
    return _round_half_away(lo), _round_half_toward(hi)


@njit(**_JIT)
def _fill_int_polygon(canvas, px, py, n, colour, mask, mx, my):
    """Fill the convex polygon with the ``n`` (at most 64) integer vertices ``px``, ``py``."""
    h = canvas.shape[0]
    ymin, ymax = py[0], py[0]
    for i in range(1, n):
        ymin = min(ymin, py[i])
        ymax = max(ymax, py[i])
    if ymax < 0 or ymin > h - 1:
        return
    slope = np.empty(n, np.float32)
    _edges(px, py, n, slope)
    for y in range(max(ymin, 0), min(ymax, h - 1) + 1):
        lo, hi = _row_span(px, py, n, slope, y)
        if lo <= hi:
            _hline(canvas, y, lo, hi, colour, mask, mx, my)


@njit(**_JIT)
def _fill_triangle(canvas, ax, ay, bx, by, cx, cy, colour):
    """``_fill_int_polygon`` for a triangle, each edge's slope computed once."""
    # sort the vertices by row: a above b above c
    if by < ay:
        ax, ay, bx, by = bx, by, ax, ay
    if cy < by:
        bx, by, cx, cy = cx, cy, bx, by
        if by < ay:
            ax, ay, bx, by = bx, by, ax, ay
    h = canvas.shape[0]
    if cy < 0 or ay > h - 1:
        return
    if ay == cy:  # a flat triangle: one row
        _span(canvas, ay, min(ax, bx, cx), max(ax, bx, cx), colour)
        return
    s_ac = np.float32(cx - ax) / np.float32(cy - ay)
    s_ab = np.float32(bx - ax) / np.float32(by - ay) if by > ay else np.float32(0.0)
    s_bc = np.float32(cx - bx) / np.float32(cy - by) if cy > by else np.float32(0.0)
    for y in range(max(ay, 0), min(cy, h - 1) + 1):
        xl = _edge_x(ax, ay, s_ac, y)
        if y < by:
            xs = _edge_x(ax, ay, s_ab, y)
        elif y > by:
            xs = _edge_x(bx, by, s_bc, y)
        else:
            xs = np.float32(bx)
            if ay == by:  # the flat top edge spans a..b
                xl = min(xl, np.float32(ax)) if ax < bx else max(xl, np.float32(ax))
        lo, hi = min(xl, xs), max(xl, xs)
        _span(canvas, y, _round_half_away(lo), _round_half_toward(hi), colour)


_NO_MASK = np.zeros((0, 0), dtype=np.bool_)


@njit(**_JIT)
def fill_polygons(canvas, xy, starts, colours):
    """Fill convex polygons in order (later ones on top).

    Args:
        canvas: (H, W) uint32 packed colours, drawn in place.
        xy: (M, 2) float64 vertices (pixels) of all polygons, one after another.
        starts: (N + 1,) int64; polygon ``i`` is ``xy[starts[i]:starts[i + 1]]`` (at most 64 vertices).
        colours: (N,) uint32 packed colours.
    """
    px = np.empty(64, np.int64)
    py = np.empty(64, np.int64)
    for i in range(len(colours)):
        s, e = starts[i], starts[i + 1]
        n = min(e - s, 64)
        if n == 3:
            _fill_triangle(
                canvas,
                _to_int(xy[s, 0]),
                _to_int(xy[s, 1]),
                _to_int(xy[s + 1, 0]),
                _to_int(xy[s + 1, 1]),
                _to_int(xy[s + 2, 0]),
                _to_int(xy[s + 2, 1]),
                colours[i],
            )
            continue
        if n < 1:
            continue
        for k in range(n):
            px[k] = _to_int(xy[s + k, 0])
            py[k] = _to_int(xy[s + k, 1])
        _fill_int_polygon(canvas, px, py, n, colours[i], _NO_MASK, 0, 0)


@njit(**_JIT)
def _thin_line(canvas, x0, y0, x1, y1, colour):
    """Bresenham from (x0, y0) to (x1, y1), both end points included."""
    h, w = canvas.shape
    dx, dy = abs(x1 - x0), abs(y1 - y0)
    sx = 1 if x1 >= x0 else -1
    sy = 1 if y1 >= y0 else -1
    x, y = x0, y0
    if dx > dy:
        e = 2 * dy - dx
        for _ in range(dx + 1):
            if 0 <= x < w and 0 <= y < h:
                canvas[y, x] = colour
            if e >= 0:
                y += sy
                e -= 2 * dx
            e += 2 * dy
            x += sx
    else:
        e = 2 * dx - dy
        for _ in range(dy + 1):
            if 0 <= x < w and 0 <= y < h:
                canvas[y, x] = colour
            if e >= 0:
                x += sx
                e -= 2 * dy
            e += 2 * dx
            y += sy


@njit(**_JIT)
def _wide_line(canvas, x0, y0, x1, y1, width, colour, mask, mx, my):
    """A line of ``width`` pixels between integer end points, as a filled quadrilateral."""
    dx, dy = x1 - x0, y1 - y0
    if dx == 0 and dy == 0:
        h, w = canvas.shape
        if 0 <= x0 < w and 0 <= y0 < h:
            _hline(canvas, y0, x0, x0, colour, mask, mx, my)
        return
    length = np.sqrt(float(dx * dx + dy * dy))
    half = (width - 1) / 2.0
    wide = _round_half_away(half) / length  # the side the perpendicular (-dy, dx) points to
    narrow = _round_half_toward(half) / length
    ox_n, ox_w = _round_half_toward(narrow * dy), _round_half_toward(wide * dy)
    oy_n, oy_w = _round_half_toward(narrow * dx), _round_half_toward(wide * dx)
    px = np.empty(4, np.int64)
    py = np.empty(4, np.int64)
    px[0], py[0] = x0 - ox_n, y0 + oy_w
    px[1], py[1] = x1 - ox_n, y1 + oy_w
    px[2], py[2] = x1 + ox_w, y1 - oy_n
    px[3], py[3] = x0 + ox_w, y0 - oy_n
    _fill_int_polygon(canvas, px, py, 4, colour, mask, mx, my)


@njit(**_JIT)
def _line(canvas, x0, y0, x1, y1, width, colour):
    a, b, c, d = _to_int(x0), _to_int(y0), _to_int(x1), _to_int(y1)
    if width <= 1:
        _thin_line(canvas, a, b, c, d, colour)
    else:
        _wide_line(canvas, a, b, c, d, width, colour, _NO_MASK, 0, 0)


@njit(**_JIT)
def draw_lines(canvas, segments, widths, colours):
    """Draw lines in order.

    Args:
        canvas: (H, W) uint32, drawn in place.
        segments: (N, 4) float64 ``x0, y0, x1, y1`` pixels.
        widths: (N,) int64 line widths in pixels.
        colours: (N,) uint32 packed colours.
    """
    for i in range(len(colours)):
        _line(canvas, segments[i, 0], segments[i, 1], segments[i, 2], segments[i, 3], widths[i], colours[i])


@njit(**_JIT)
def _ellipse_span(cx, cy, ax, ay, y):
    """Integer x range of the points of row ``y`` inside the ellipse (empty when lo > hi)."""
    t = (y - cy) / ay
    r = 1.0 - t * t
    if r < 0.0:
        return 1, 0
    half = ax * np.sqrt(r)
    return int(np.ceil(cx - half)), int(np.floor(cx + half))


@njit(**_JIT)
def _ellipse(canvas, bx0, by0, bx1, by1, colour, ring):
    """Fill the ellipse in a box (or its outline ``ring`` pixels wide when ``ring > 0``)."""
    x0, y0, x1, y1 = _to_int(bx0), _to_int(by0), _to_int(bx1), _to_int(by1)
    if x1 < x0 or y1 < y0 or (x1 == x0 and y1 == y0):
        return
    h = canvas.shape[0]
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    ax, ay = 0.5 * (x1 - x0) + 0.4, 0.5 * (y1 - y0) + 0.4
    ix0, iy0, ix1, iy1 = x0 + ring, y0 + ring, x1 - ring, y1 - ring
    inner = ring > 0 and ix1 >= ix0 and iy1 >= iy0
    iax, iay = 0.5 * (ix1 - ix0) + 0.4, 0.5 * (iy1 - iy0) + 0.4
    for y in range(max(y0, 0), min(y1, h - 1) + 1):
        lo, hi = _ellipse_span(cx, cy, ax, ay, y)
        if lo > hi:
            continue
        if ring <= 0:
            _hline(canvas, y, lo, hi, colour, _NO_MASK, 0, 0)
            continue
        ilo, ihi = 1, 0
        if inner:
            ilo, ihi = _ellipse_span(cx, cy, iax, iay, y)
        if ilo > ihi:
            _hline(canvas, y, lo, hi, colour, _NO_MASK, 0, 0)
        else:
            _hline(canvas, y, lo, ilo - 1, colour, _NO_MASK, 0, 0)
            _hline(canvas, y, ihi + 1, hi, colour, _NO_MASK, 0, 0)


@njit(**_JIT)
def draw_items(canvas, kinds, geometry, widths, colours):
    """Draw a depth-ordered mix of lines and ellipses (the stick figure), first one at the back.

    Args:
        canvas: (H, W) uint32, drawn in place.
        kinds: (N,) int64 :data:`LINE`, :data:`ELLIPSE` or :data:`ELLIPSE_OUTLINE`.
        geometry: (N, 4) float64 pixels: a line's end points or an ellipse's box ``x0, y0, x1, y1``.
        widths: (N,) int64 line or outline widths in pixels (ignored for filled ellipses).
        colours: (N,) uint32 packed colours.
    """
    for i in range(len(kinds)):
        g = geometry[i]
        if kinds[i] == LINE:
            _line(canvas, g[0], g[1], g[2], g[3], widths[i], colours[i])
        elif kinds[i] == ELLIPSE:
            _ellipse(canvas, g[0], g[1], g[2], g[3], colours[i], 0)
        else:
            _ellipse(canvas, g[0], g[1], g[2], g[3], colours[i], max(1, widths[i]))


@njit(**_JIT)
def draw_rings(canvas, xy, starts, width, colour):
    """Outline polygons ``width`` pixels wide, inside each polygon only (nothing spills outward).

    Args:
        canvas: (H, W) uint32, drawn in place.
        xy: (M, 2) float64 vertices (pixels); polygon ``i`` is ``xy[starts[i]:starts[i + 1]]``.
        starts: (N + 1,) int64, at most 64 vertices a polygon.
        width: outline width in pixels.
        colour: packed colour.
    """
    h, w = canvas.shape
    px = np.empty(64, np.int64)
    py = np.empty(64, np.int64)
    for i in range(len(starts) - 1):
        s, e = starts[i], starts[i + 1]
        n = min(e - s, 64)
        if n < 3:
            continue
        for k in range(n):
            px[k] = _to_int(xy[s + k, 0])
            py[k] = _to_int(xy[s + k, 1])
        x0, x1, y0, y1 = px[0], px[0], py[0], py[0]
        for k in range(1, n):
            x0, x1 = min(x0, px[k]), max(x1, px[k])
            y0, y1 = min(y0, py[k]), max(y1, py[k])
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, w - 1), min(y1, h - 1)
        if x1 < x0 or y1 < y0:
            continue
        # the polygon's inside, as a mask over its bounding box
        inside = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint32)
        local_x = px[:n] - x0
        local_y = py[:n] - y0
        _fill_int_polygon(inside, local_x, local_y, n, np.uint32(1), _NO_MASK, 0, 0)
        mask = inside != 0
        line_w = 2 * width - 1
        for k in range(n):
            j = k + 1 if k + 1 < n else 0
            if line_w <= 1:
                _thin_line(canvas, px[k], py[k], px[j], py[j], colour)
            else:
                _wide_line(canvas, px[k], py[k], px[j], py[j], line_w, colour, mask, x0, y0)


@njit(**_JIT)
def fill_background(canvas, rows, floor, floor_colour, sky, x0, x1):
    """Start a frame: the gradient (row ``y`` is ``rows[y]``) with the floor polygon over it.

    One pass over the canvas, the floor drawn as :func:`fill_polygons` would draw it. Rows above
    ``sky`` (the "sky": the caller guarantees nothing but the dancer is drawn there, and only in
    columns ``x0..x1``) are filled in those columns only; :func:`reduce_rgb` and
    :func:`reduce_rgb_yuv420` take the rest of those rows from the precomputed gradient.

    Args:
        canvas: (H, W) uint32, overwritten.
        rows: (H,) uint32 packed colour of each row.
        floor: (N, 2) float64 vertices (pixels) of the convex floor polygon; N < 3 for no floor.
        floor_colour: packed colour.
        sky, x0, x1: canvas rows ``y < sky`` are filled in columns ``x0..x1`` only (none when
            ``x1 < x0``); 0 fills everything.
    """
    h, w = canvas.shape
    n = min(len(floor), 64)
    px = np.empty(max(n, 1), np.int64)
    py = np.empty(max(n, 1), np.int64)
    slope = np.empty(max(n, 1), np.float32)
    for k in range(n):
        px[k] = _to_int(floor[k, 0])
        py[k] = _to_int(floor[k, 1])
    _edges(px, py, n, slope)
    for y in range(h):
        c = rows[y]
        if y < sky:
            for x in range(max(x0, 0), min(x1, w - 1) + 1):
                canvas[y, x] = c
            continue
        lo, hi = 1, 0
        if n >= 3:
            lo, hi = _row_span(px, py, n, slope, y)
            lo, hi = max(lo, 0), min(hi, w - 1)
        if lo > hi:
            for x in range(w):
                canvas[y, x] = c
            continue
        for x in range(lo):
            canvas[y, x] = c
        for x in range(lo, hi + 1):
            canvas[y, x] = floor_colour
        for x in range(hi + 1, w):
            canvas[y, x] = c


@njit(**_JIT)
def _mean2(c0, c1, ox):
    """The 2 x 2 mean (rounded half up) of canvas rows ``c0``, ``c1`` at output column ``ox``:
    red and blue summed together in one integer (16 bits each)."""
    p, q = np.uint64(c0[2 * ox]), np.uint64(c0[2 * ox + 1])
    u, v = np.uint64(c1[2 * ox]), np.uint64(c1[2 * ox + 1])
    rb = (p & 0xFF00FF) + (q & 0xFF00FF) + (u & 0xFF00FF) + (v & 0xFF00FF) + 0x20002
    gg = (p & 0xFF00) + (q & 0xFF00) + (u & 0xFF00) + (v & 0xFF00) + 0x200
    return np.int32((rb >> 2) & 0xFF), np.int32((gg >> 10) & 0xFF), np.int32((rb >> 18) & 0xFF)


@njit(**_JIT)
def _reduce2(canvas, out, sky, x0, x1, bg):
    """``reduce_rgb`` for factor 2."""
    oh, ow = out.shape[0], out.shape[1]
    for oy in range(oh):
        r0 = canvas[2 * oy]
        r1 = canvas[2 * oy + 1]
        o = out[oy]
        lo, hi = 0, ow
        if 2 * oy + 1 < sky:
            for ox in range(ow):
                o[ox, 0], o[ox, 1], o[ox, 2] = bg[oy, 0], bg[oy, 1], bg[oy, 2]
            lo, hi = max(x0 // 2, 0), min((x1 + 1) // 2, ow)
        for ox in range(lo, hi):
            r, g, b = _mean2(r0, r1, ox)
            o[ox, 0] = r
            o[ox, 1] = g
            o[ox, 2] = b


@njit(**_JIT)
def reduce_rgb(canvas, factor, out, sky, x0, x1, bg):
    """Box-filter ``canvas`` by ``factor`` into ``out`` (H, W, 3) uint8, rounding half up.

    The mean of each ``factor`` x ``factor`` block is ``(sum + n // 2) * (2**24 // n) >> 24``
    with ``n = factor**2`` (exact for factors 1, 2 and 4), as PIL's ``Image.reduce`` rounds.
    With factor 2, output rows above ``sky // 2`` outside canvas columns ``x0..x1`` are the
    gradient's, ``bg`` (H, 3) uint8 (see :func:`fill_background`); other factors reduce it all.
    """
    if factor == 2:
        _reduce2(canvas, out, sky, x0, x1, bg)
        return
    oh, ow = out.shape[0], out.shape[1]
    n = factor * factor
    half = n // 2
    mult = (1 << 24) // n
    for oy in range(oh):
        for ox in range(ow):
            r = 0
            g = 0
            b = 0
            for dy in range(factor):
                row = oy * factor + dy
                for dx in range(factor):
                    c = canvas[row, ox * factor + dx]
                    r += c & 0xFF
                    g += (c >> 8) & 0xFF
                    b += (c >> 16) & 0xFF
            out[oy, ox, 0] = ((r + half) * mult) >> 24
            out[oy, ox, 1] = ((g + half) * mult) >> 24
            out[oy, ox, 2] = ((b + half) * mult) >> 24


# BT.601 limited range in fixed point: Y with 16 fractional bits; U, V from 2 x 2 sums (4x the
# block mean) with 18
_YR, _YG, _YB = 16829, 33039, 6416  # 219/255 * (0.299, 0.587, 0.114) * 2**16
_UR, _UG, _UB = -9714, -19070, 28784  # 224/255 * (-0.168736, -0.331264, 0.5) * 2**16
_VR, _VG, _VB = 28784, -24103, -4681  # 224/255 * (0.5, -0.418688, -0.081312) * 2**16
_Y_ADD = (16 << 16) + (1 << 15)
_C_ADD = (128 << 18) + (1 << 17)


@njit(**_JIT)
def _luma(r, g, b):
    return (_YR * r + _YG * g + _YB * b + _Y_ADD) >> 16


@njit(**_JIT)
def rgb_to_yuv420(rgb, out, y0, y1):
    """Rows ``y0 <= y < y1`` (even) of RGB (H, W, 3) uint8 into planar YUV 4:2:0 (I420) ``out``.

    ``out`` is (H * W * 3 // 2,) uint8: the Y plane, then U and V at half size. BT.601 limited
    range, as ffmpeg converts rgb24 for libx264 by default: Y in 16-235, U and V in 16-240;
    chroma is the mean of each 2 x 2 block (sited at the block centre). H and W are even.
    """
    h, w = rgb.shape[0], rgb.shape[1]
    cw = w // 2
    u0 = h * w
    v0 = u0 + (h // 2) * cw
    for cy in range(max(y0, 0) // 2, min(y1, h) // 2):
        top = rgb[2 * cy]
        bot = rgb[2 * cy + 1]
        ytop = 2 * cy * w
        ybot = ytop + w
        for cx in range(cw):
            x = 2 * cx
            r = np.int32(0)
            g = np.int32(0)
            b = np.int32(0)
            for dx in range(2):
                r0, g0, b0 = np.int32(top[x + dx, 0]), np.int32(top[x + dx, 1]), np.int32(top[x + dx, 2])
                r1, g1, b1 = np.int32(bot[x + dx, 0]), np.int32(bot[x + dx, 1]), np.int32(bot[x + dx, 2])
                out[ytop + x + dx] = _luma(r0, g0, b0)
                out[ybot + x + dx] = _luma(r1, g1, b1)
                r += r0 + r1
                g += g0 + g1
                b += b0 + b1
            out[u0 + cy * cw + cx] = (_UR * r + _UG * g + _UB * b + _C_ADD) >> 18
            out[v0 + cy * cw + cx] = (_VR * r + _VG * g + _VB * b + _C_ADD) >> 18


@njit(**_JIT)
def reduce_rgb_yuv420(canvas, factor, rgb, yuv, sky, x0, x1, bg, bg_yuv):
    """:func:`reduce_rgb` into ``rgb`` and :func:`rgb_to_yuv420` of the result into ``yuv``, one pass.

    The output height and width must be even. Factor 2 is fused (each 4 x 4 canvas block gives
    2 x 2 output pixels and their chroma sample), and sky rows outside ``x0..x1`` come from the
    gradient: ``bg`` (H, 3) RGB and ``bg_yuv`` (H // 2, 4) uint8, each chroma row's Y of its two
    output rows, U and V (``sky`` a multiple of 4). Other factors run the two steps in full.
    """
    oh, ow = rgb.shape[0], rgb.shape[1]
    if factor != 2:
        reduce_rgb(canvas, factor, rgb, 0, 0, -1, bg)
        rgb_to_yuv420(rgb, yuv, 0, oh)
        return
    cw = ow // 2
    u0 = oh * ow
    v0 = u0 + (oh // 2) * cw
    for cy in range(oh // 2):
        a0, a1 = canvas[4 * cy], canvas[4 * cy + 1]
        b0, b1 = canvas[4 * cy + 2], canvas[4 * cy + 3]
        top, bot = rgb[2 * cy], rgb[2 * cy + 1]
        yt, yb = 2 * cy * ow, (2 * cy + 1) * ow
        lo, hi = 0, cw
        if 4 * cy + 3 < sky:
            for x in range(ow):
                top[x, 0], top[x, 1], top[x, 2] = bg[2 * cy, 0], bg[2 * cy, 1], bg[2 * cy, 2]
                bot[x, 0], bot[x, 1], bot[x, 2] = bg[2 * cy + 1, 0], bg[2 * cy + 1, 1], bg[2 * cy + 1, 2]
                yuv[yt + x] = bg_yuv[cy, 0]
                yuv[yb + x] = bg_yuv[cy, 1]
            for c in range(cw):
                yuv[u0 + cy * cw + c] = bg_yuv[cy, 2]
                yuv[v0 + cy * cw + c] = bg_yuv[cy, 3]
            lo, hi = max(x0 // 4, 0), min((x1 + 1) // 4, cw)
        for cx in range(lo, hi):
            x = 2 * cx
            r0, g0, c0 = _mean2(a0, a1, x)
            r1, g1, c1 = _mean2(a0, a1, x + 1)
            r2, g2, c2 = _mean2(b0, b1, x)
            r3, g3, c3 = _mean2(b0, b1, x + 1)
            top[x, 0], top[x, 1], top[x, 2] = r0, g0, c0
            top[x + 1, 0], top[x + 1, 1], top[x + 1, 2] = r1, g1, c1
            bot[x, 0], bot[x, 1], bot[x, 2] = r2, g2, c2
            bot[x + 1, 0], bot[x + 1, 1], bot[x + 1, 2] = r3, g3, c3
            yuv[yt + x] = _luma(r0, g0, c0)
            yuv[yt + x + 1] = _luma(r1, g1, c1)
            yuv[yb + x] = _luma(r2, g2, c2)
            yuv[yb + x + 1] = _luma(r3, g3, c3)
            rs, gs, bs = r0 + r1 + r2 + r3, g0 + g1 + g2 + g3, c0 + c1 + c2 + c3
            yuv[u0 + cy * cw + cx] = (_UR * rs + _UG * gs + _UB * bs + _C_ADD) >> 18
            yuv[v0 + cy * cw + cx] = (_VR * rs + _VG * gs + _VB * bs + _C_ADD) >> 18


@njit(**_JIT)
def blend_mask(rgb, mask, x, y, r, g, b):
    """Blend the colour ``(r, g, b)`` into ``rgb`` (H, W, 3) uint8 through an 8-bit coverage mask
    (h, w) placed at column ``x``, row ``y`` (clipped), rounding as PIL's ``draw_bitmap`` does:
    ``out = ((t >> 8) + t) >> 8`` with ``t = dst (255 - m) + ink m + 128``."""
    h, w = rgb.shape[0], rgb.shape[1]
    ink = (np.int32(r), np.int32(g), np.int32(b))
    for j in range(mask.shape[0]):
        yy = y + j
        if yy < 0 or yy >= h:
            continue
        for i in range(mask.shape[1]):
            xx = x + i
            m = np.int32(mask[j, i])
            if xx < 0 or xx >= w or m == 0:
                continue
            for ch in range(3):
                t = np.int32(rgb[yy, xx, ch]) * (255 - m) + ink[ch] * m + 128
                rgb[yy, xx, ch] = ((t >> 8) + t) >> 8


@njit(**_JIT)
def blend_rgba(rgb, src, x, y):
    """Paste an RGBA image (h, w, 4) uint8 over ``rgb`` at column ``x``, row ``y`` (clipped)
    through its alpha, rounding as PIL's ``paste(src, box, src)`` does."""
    h, w = rgb.shape[0], rgb.shape[1]
    for j in range(src.shape[0]):
        yy = y + j
        if yy < 0 or yy >= h:
            continue
        for i in range(src.shape[1]):
            xx = x + i
            a = np.int32(src[j, i, 3])
            if xx < 0 or xx >= w or a == 0:
                continue
            for ch in range(3):
                t = np.int32(rgb[yy, xx, ch]) * (255 - a) + np.int32(src[j, i, ch]) * a + 128
                rgb[yy, xx, ch] = ((t >> 8) + t) >> 8


@njit(**_JIT)
def mannequin_triangles(
    joints, rotations, local, vertex_joint, faces, face_colour, cam_rotation, eye, focal, cx, cy, light, near
):
    """The visible, flat-shaded triangles of the convex mannequin in one frame, far to near.

    Args:
        joints: (J, 3) world joint positions (metres); rotations: (J, 3, 3) world joint rotations.
        local: (V, 3) hull vertices relative to their joint; vertex_joint: (V,) their joint.
        faces: (F, 3) vertex indices, counter-clockwise seen from outside; face_colour: (F, 3).
        cam_rotation: (3, 3) rows = camera right, up, forward; eye: (3,) camera position.
        focal, cx, cy: pinhole camera in pixels (v grows downward from ``cy``).
        light: (3,) unit direction toward the light (world).
        near: near-plane depth (metres); faces crossing it are dropped.

    Returns:
        xy (3 N, 2) float64 pixel vertices, three per triangle, in painter's order (far first,
        ties in face order), and colours (N,) uint32 packed. A face is kept when it faces the
        camera; its shade is ``0.42 + 0.58 * max(0, n . light)`` of its colour.
    """
    nv = local.shape[0]
    pc = np.empty((nv, 3))
    for v in range(nv):
        j = vertex_joint[v]
        w0 = (
            joints[j, 0]
            + rotations[j, 0, 0] * local[v, 0]
            + rotations[j, 0, 1] * local[v, 1]
            + rotations[j, 0, 2] * local[v, 2]
        )
        w1 = (
            joints[j, 1]
            + rotations[j, 1, 0] * local[v, 0]
            + rotations[j, 1, 1] * local[v, 1]
            + rotations[j, 1, 2] * local[v, 2]
        )
        w2 = (
            joints[j, 2]
            + rotations[j, 2, 0] * local[v, 0]
            + rotations[j, 2, 1] * local[v, 1]
            + rotations[j, 2, 2] * local[v, 2]
        )
        d0, d1, d2 = w0 - eye[0], w1 - eye[1], w2 - eye[2]
        for i in range(3):
            pc[v, i] = cam_rotation[i, 0] * d0 + cam_rotation[i, 1] * d1 + cam_rotation[i, 2] * d2
    nf = faces.shape[0]
    keep = np.empty(nf, np.int64)
    depth = np.empty(nf)
    shade = np.empty(nf)
    n = 0
    for f in range(nf):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        if pc[a, 2] <= near or pc[b, 2] <= near or pc[c, 2] <= near:
            continue
        e1x, e1y, e1z = pc[b, 0] - pc[a, 0], pc[b, 1] - pc[a, 1], pc[b, 2] - pc[a, 2]
        e2x, e2y, e2z = pc[c, 0] - pc[a, 0], pc[c, 1] - pc[a, 1], pc[c, 2] - pc[a, 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        mx = (pc[a, 0] + pc[b, 0] + pc[c, 0]) / 3.0
        my = (pc[a, 1] + pc[b, 1] + pc[c, 1]) / 3.0
        mz = (pc[a, 2] + pc[b, 2] + pc[c, 2]) / 3.0
        # the camera sits at the origin looking down +z: visible faces point back at it
        if nx * mx + ny * my + nz * mz >= 0.0:
            continue
        # the normal in world coordinates (the rotation is orthonormal: its transpose inverts it)
        wx = nx * cam_rotation[0, 0] + ny * cam_rotation[1, 0] + nz * cam_rotation[2, 0]
        wy = nx * cam_rotation[0, 1] + ny * cam_rotation[1, 1] + nz * cam_rotation[2, 1]
        wz = nx * cam_rotation[0, 2] + ny * cam_rotation[1, 2] + nz * cam_rotation[2, 2]
        norm = max(np.sqrt(wx * wx + wy * wy + wz * wz), 1e-12)
        lit = (wx * light[0] + wy * light[1] + wz * light[2]) / norm
        keep[n] = f
        depth[n] = -mz
        shade[n] = 0.42 + 0.58 * min(max(lit, 0.0), 1.0)
        n += 1
    order = np.argsort(depth[:n], kind="mergesort")  # stable: equal depths keep face order
    xy = np.empty((3 * n, 2))
    colours = np.empty(n, np.uint32)
    for i in range(n):
        f = keep[order[i]]
        s = shade[order[i]]
        for k in range(3):
            v = faces[f, k]
            z = max(pc[v, 2], near)
            xy[3 * i + k, 0] = cx + focal * pc[v, 0] / z
            xy[3 * i + k, 1] = cy - focal * pc[v, 1] / z
        r = int(min(max(face_colour[f, 0] * s, 0.0), 255.0))
        g = int(min(max(face_colour[f, 1] * s, 0.0), 255.0))
        b = int(min(max(face_colour[f, 2] * s, 0.0), 255.0))
        colours[i] = r | (g << 8) | (b << 16)
    return xy, colours


@njit(**_JIT)
def draw_grid(
    canvas, a, b, eye, cam_rotation, focal, cx, cy, near, grid_rgb, floor_rgb, fade_from, fade_len, width
):
    """Draw floor grid pieces that fade from the grid colour into the floor colour with depth.

    Args:
        canvas: (H, W) uint32, drawn in place.
        a, b: (N, 3) world end points of the pieces (metres, on the floor).
        eye, cam_rotation, focal, cx, cy: the camera (see :func:`mannequin_triangles`).
        near: near-plane depth (metres); pieces are clipped to it.
        grid_rgb, floor_rgb: (3,) float64 colours 0-255.
        fade_from, fade_len: a piece at mean depth d is ``clip((d - fade_from) / fade_len, 0, 1)``
            of the way from the grid colour to the floor colour (rounded half to even per channel);
            fully faded pieces and pieces whose bounding box misses the canvas are skipped.
        width: line width in pixels.
    """
    h, w = canvas.shape
    pa = np.empty(3)
    pb = np.empty(3)
    for i in range(a.shape[0]):
        for r in range(3):
            pa[r] = (
                cam_rotation[r, 0] * (a[i, 0] - eye[0])
                + cam_rotation[r, 1] * (a[i, 1] - eye[1])
                + cam_rotation[r, 2] * (a[i, 2] - eye[2])
            )
            pb[r] = (
                cam_rotation[r, 0] * (b[i, 0] - eye[0])
                + cam_rotation[r, 1] * (b[i, 1] - eye[1])
                + cam_rotation[r, 2] * (b[i, 2] - eye[2])
            )
        za, zb = pa[2], pb[2]
        if za <= near and zb <= near:
            continue
        if za <= near or zb <= near:
            t = (near - za) / (zb - za)
            cut0 = pa[0] + t * (pb[0] - pa[0])
            cut1 = pa[1] + t * (pb[1] - pa[1])
            cut2 = pa[2] + t * (pb[2] - pa[2])
            if za <= near:
                pa[0], pa[1], pa[2] = cut0, cut1, cut2
            else:
                pb[0], pb[1], pb[2] = cut0, cut1, cut2
        depth = 0.5 * (pa[2] + pb[2])
        fade = min(max((depth - fade_from) / fade_len, 0.0), 1.0)
        if fade >= 1.0:
            continue
        za, zb = max(pa[2], near), max(pb[2], near)
        u0, v0 = cx + focal * pa[0] / za, cy - focal * pa[1] / za
        u1, v1 = cx + focal * pb[0] / zb, cy - focal * pb[1] / zb
        if max(u0, u1) < 0 or min(u0, u1) >= w or max(v0, v1) < 0 or min(v0, v1) >= h:
            continue
        colour = np.uint32(0)
        for ch in range(3):
            c = int(np.rint(grid_rgb[ch] + (floor_rgb[ch] - grid_rgb[ch]) * fade))
            colour |= np.uint32(c) << np.uint32(8 * ch)
        _line(canvas, u0, v0, u1, v1, width, colour)
