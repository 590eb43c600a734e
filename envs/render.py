"""Pure-JAX planar rasteriser: 64x64x3 uint8 frames of CartPole and Walker.

Every shape is evaluated per pixel by broadcasting the pixel grid against the shapes
(walker: [K, 1, 1] x [1, 64, 64]) with elementwise ops only: on the CPU a
matrix-product formulation was ~10x slower because XLA did not fuse it (measured on a
2-core CPU). Coverage is the exact 1-D box-filter overlap along each shape axis, so thin
(~1 px) features still show as partial colour, as with the authors' PIL bilinear resize
(docs/method.md 9.4).

Coordinates: continuous pixel coords (u, v) = (column, row); pixel (r, c) has centre
(c + 0.5, r + 0.5); v grows downward.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import scipy.ndimage

Array = jax.Array
SIZE = 64

# --- CartPole: gym's 600x400 (W x H) pygame image, resized to 64x64 -------------------
_GYM_W, _GYM_H = 600.0, 400.0
SX = SIZE / _GYM_W  # native px -> output px, horizontal (0.1067)
SY = SIZE / _GYM_H  # vertical (0.16): 1.5x more than SX, the resize squash
SQUASH = SY / SX  # 1.5
_GYM_SCALE = _GYM_W / 4.8  # 125 native px per metre: fixed view x in [-2.4, 2.4]
CART_PX_PER_M = _GYM_SCALE * SX  # 13.33 output px per metre of cart travel
POLE_PX_PER_M = _GYM_SCALE * SY  # 20 output px per metre when upright: 40 L px
TRACK_V = 48.5  # track line centre: row 48 (gym: 100 native px above the bottom)
_CART_HW, _CART_HH = 25.0 * SX, 15.0 * SY  # half sizes of the 50x30 cart: 2.67, 2.4
_AXLE_OFFSET = 7.5 * SY  # pivot sits cartheight/4 above the cart centre
_POLE_HW = 5.0  # pole half-width, native px (10 px wide -> ~1.07 output px)
_AXLE_R = 5.0  # axle radius, native px

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
POLE_RGB = (202, 152, 101)  # gym's tan
AXLE_RGB = (129, 132, 203)  # gym's blue-grey

# --- Walker: side view, 4:3 of world squashed to the square (as dm_control 320x240) ---
VIEW_W = 3.2  # metres across the frame, centred on cam_x
VIEW_Z = (-0.35, 2.05)  # z at the bottom and top edges
WALKER_PX_PER_M_X = SIZE / VIEW_W  # 20
WALKER_PX_PER_M_Z = SIZE / (VIEW_Z[1] - VIEW_Z[0])  # 26.7
_WALKER_PX_PER_M = float(np.sqrt(WALKER_PX_PER_M_X * WALKER_PX_PER_M_Z))
FLOOR_TILE = 0.25  # checker tile size in metres (world-fixed, so it scrolls)
BODY_RGB = (0.7, 0.5, 0.3)  # dm_control material "self"
SKY_TOP, SKY_HORIZON = (0.4, 0.6, 0.8), (0.08, 0.12, 0.2)  # dm_control-like gradient
FLOOR_RGB = ((0.12, 0.22, 0.36), (0.26, 0.4, 0.56))  # two checker blues
_AMBIENT = 0.45  # headlight ambient (dm_control 0.4); the rest is tube-like diffuse


def _grid() -> tuple[Array, Array]:
    """Pixel-centre coords (u, v), each [64, 64, 1], so they broadcast against [K]."""
    c = jnp.arange(SIZE, dtype=jnp.float32) + 0.5
    return c[None, :, None], c[:, None, None]


def interval_coverage(t: Array, half: Array) -> Array:
    """Overlap (0..1) of a unit pixel centred at offset t with [-half, half]."""
    # Exact 1-D box filter; unlike clip(0.5 - sdf) it stays right for widths below 1 px.
    return jnp.clip(jnp.minimum(t + 0.5, half) - jnp.maximum(t - 0.5, -half), 0.0, 1.0)


def over(dst: Array, rgb: Array, alpha: Array) -> Array:
    """Composite colour rgb [..., 3] with coverage alpha [..., 1] over dst [..., 3]."""
    return dst * (1.0 - alpha) + rgb * alpha


def segment_distance2(
    px: Array, pz: Array, ax: Array, az: Array, bx: Array, bz: Array
) -> Array:
    """Squared distance from points (px, pz) to segments a->b; inputs broadcast
    (e.g. pixels [64, 64, 1] against shapes [K] -> [64, 64, K])."""
    # Component-wise: with (x, z) as a size-2 minor axis the walker ran 3.7x slower.
    abx, abz = bx - ax, bz - az
    inv = 1.0 / jnp.maximum(abx * abx + abz * abz, 1e-12)
    t = jnp.clip(((px - ax) * abx + (pz - az) * abz) * inv, 0.0, 1.0)
    ox, oz = px - (ax + t * abx), pz - (az + t * abz)
    return ox * ox + oz * oz


def _to_uint8(img: Array) -> Array:
    return jnp.clip(jnp.round(img), 0.0, 255.0).astype(jnp.uint8)


def cartpole_frame(x: Array, theta: Array, length: Array) -> Array:
    """Cart x [], pole angle theta [] (+: to +x), half-length [] -> [64, 64, 3] u8."""
    u, v = _grid()
    x, theta, length = (jnp.asarray(a, jnp.float32) for a in (x, theta, length))
    cu = (x + 2.4) * CART_PX_PER_M  # cart centre column (continuous)
    img = jnp.full((SIZE, SIZE, 3), 255.0, jnp.float32)

    cart = interval_coverage(u - cu, _CART_HW) * interval_coverage(
        v - TRACK_V, _CART_HH
    )
    img = over(img, jnp.asarray(BLACK, jnp.float32), cart)

    # Pole: gym's 10 x 250L native-px box from 5 px below the pivot, rotated by theta,
    # then squashed by (SX, SY). Measure along/across in native px, and divide by the
    # gradient norm of each coordinate w.r.t. output px to get output-px distances.
    pv = TRACK_V - _AXLE_OFFSET
    dx, dy = (u - cu) / SX, -(v - pv) / SY  # native offsets from the pivot, y up
    s, c = jnp.sin(theta), jnp.cos(theta)
    along, across = dx * s + dy * c, dx * c - dy * s
    g_along = jnp.sqrt((s / SX) ** 2 + (c / SY) ** 2)
    g_across = jnp.sqrt((c / SX) ** 2 + (s / SY) ** 2)
    pole_len = 2.0 * length * _GYM_SCALE  # native px
    mid, half = 0.5 * pole_len - _POLE_HW, 0.5 * pole_len
    pole = interval_coverage((along - mid) / g_along, half / g_along)
    pole = pole * interval_coverage(across / g_across, _POLE_HW / g_across)
    img = over(img, jnp.asarray(POLE_RGB, jnp.float32), pole)

    # Axle: a circle of radius 5 native px (an ellipse 0.53 x 0.8 output px).
    ru, rv = _AXLE_R * SX, _AXLE_R * SY
    q = jnp.sqrt(((u - cu) / ru) ** 2 + ((v - pv) / rv) ** 2 + 1e-12)
    grad = jnp.sqrt(((u - cu) / ru**2) ** 2 + ((v - pv) / rv**2) ** 2 + 1e-12) / q
    axle = jnp.clip(0.5 - (q - 1.0) / grad, 0.0, 1.0)
    img = over(img, jnp.asarray(AXLE_RGB, jnp.float32), axle)

    track = interval_coverage(v - TRACK_V, 0.5)  # gym draws it last, full width
    img = over(img, jnp.asarray(BLACK, jnp.float32), track)
    return _to_uint8(img)


def _soft_square(phase: Array, tile_px: float) -> Array:
    """Anti-aliased square wave (+1 even tiles, -1 odd) of a coordinate in tiles."""
    # Signed distance (tiles) to the nearest tile edge, via a triangle wave: cheaper
    # than sin on the CPU. Box-filter coverage of an edge at d px is 0.5 + d, so the
    # soft sign is 2d.
    d = 0.5 - jnp.abs(jnp.mod(phase + 0.5, 2.0) - 1.0)
    return jnp.clip(2.0 * tile_px * d, -1.0, 1.0)


def walker_background(cam_x: Array) -> Array:
    """Sky gradient, world-fixed checker floor (z < 0); camera x [] -> [64, 64, 3]."""
    u, v = _grid()
    u, v = u[..., 0], v[..., 0]
    z = VIEW_Z[1] - v / WALKER_PX_PER_M_Z
    wx = cam_x + (u - 0.5 * SIZE) / WALKER_PX_PER_M_X
    z_h = jnp.clip(z / VIEW_Z[1], 0.0, 1.0)[..., None]  # 0 at the horizon, 1 at top
    sky = (
        jnp.asarray(SKY_HORIZON)
        + (jnp.asarray(SKY_TOP) - jnp.asarray(SKY_HORIZON)) * z_h
    )
    # Checker in (x, z): x stripes make forward motion visible; z rows fake depth.
    chk = _soft_square(wx / FLOOR_TILE, FLOOR_TILE * WALKER_PX_PER_M_X)
    chk = chk * _soft_square(
        z / (0.5 * FLOOR_TILE), 0.5 * FLOOR_TILE * WALKER_PX_PER_M_Z
    )
    t = (0.5 + 0.5 * chk)[..., None]
    floor = (
        jnp.asarray(FLOOR_RGB[0])
        + (jnp.asarray(FLOOR_RGB[1]) - jnp.asarray(FLOOR_RGB[0])) * t
    )
    floor_a = jnp.clip(0.5 - z * WALKER_PX_PER_M_Z, 0.0, 1.0)[..., None]  # AA horizon
    return over(sky, floor, floor_a)


# Capsule 0 is painted in front, K-1 at the back. The optional shade [K] scales each
# capsule's colour; its default, 1.0 for the first (K+1)//2 capsules and 0.7 for the
# rest, fits dm_control's body order (torso, right thigh/leg/foot, left thigh/leg/foot):
# the near (right) limbs are bright and in front of the dimmer far (left) ones.
def walker_frame(
    seg_a: Array, seg_b: Array, radius: Array, cam_x: Array, shade: Array | None = None
) -> Array:
    """Capsules seg_a, seg_b [K, 2] (x, z), radius [K], camera x [] -> [64, 64, 3]."""
    seg_a, seg_b = jnp.asarray(seg_a, jnp.float32), jnp.asarray(seg_b, jnp.float32)
    radius, cam_x = jnp.asarray(radius, jnp.float32), jnp.asarray(cam_x, jnp.float32)
    k = seg_a.shape[0]
    if shade is None:
        shade = jnp.where(jnp.arange(k) < (k + 1) // 2, 1.0, 0.7)
    u, v = _grid()
    # Shapes lead ([K, 1, 1] against pixels [1, 64, 64]) so the minor axis is the 64
    # pixel columns: with K minor, XLA vectorised 7-wide and ran 1.5x slower on the CPU.
    u, v = u[None, :, :, 0], v[None, :, :, 0]
    # Camera-relative world coords, so shifting bodies and camera together is exact.
    px = (u - 0.5 * SIZE) / WALKER_PX_PER_M_X
    pz = VIEW_Z[1] - v / WALKER_PX_PER_M_Z
    col = lambda a: a[:, None, None]  # [K] -> [K, 1, 1]
    ax, az = col(seg_a[:, 0] - cam_x), col(seg_a[:, 1])
    bx, bz = col(seg_b[:, 0] - cam_x), col(seg_b[:, 1])
    radius, shade = col(radius), col(jnp.asarray(shade, jnp.float32))
    d2 = segment_distance2(px, pz, ax, az, bx, bz)  # [K, 64, 64]
    # The zero level set is exact; only the 1-px AA ramp uses an isotropic scale (the
    # geometric mean of the 20 and 26.7 px/m axes): saves a sqrt and a divide per
    # pixel-shape.
    alpha = jnp.clip(0.5 - (jnp.sqrt(d2) - radius) * _WALKER_PX_PER_M, 0.0, 1.0)
    # Headlit tube: brightness ~ normal . view = sqrt(1 - (d / r)^2), darkest at rims.
    rho2 = jnp.minimum(d2 * (1.0 / radius**2), 1.0)
    light = shade * (_AMBIENT + (1.0 - _AMBIENT) * jnp.sqrt(1.0 - rho2))
    body = jnp.asarray(BODY_RGB, jnp.float32)
    # Paint back (K-1) to front (0) in an unrolled loop: front-to-back with a cumprod
    # over K was 1.4x slower on the CPU.
    img = walker_background(cam_x)
    for i in reversed(range(k)):
        img = over(img, body * light[i, :, :, None], alpha[i, :, :, None])
    return _to_uint8(255.0 * img)


# --- host-side analysis ---------------------------------------------------------------
_W = np.asarray(WHITE, np.float32)
_D = _W - np.asarray(POLE_RGB, np.float32)  # white -> tan direction
POLE_AREA_PER_PX = 2.0 * _POLE_HW * SX  # pole area (px^2) per px of upright length
POLE_ROW_MAX = int(TRACK_V - _CART_HH)  # rows >= 46 hold the cart: never measured
# Upright pole length below row POLE_ROW_MAX (0.8 px below the pivot + 1.3 px above
# it), so pole_extent_px(frame) ~ 40 L; checked on clean cartpole_frame renders.
AXLE_HIDDEN_PX = TRACK_V - _AXLE_OFFSET + _POLE_HW * SY - POLE_ROW_MAX


def pole_alpha(frame: np.ndarray) -> np.ndarray:
    """Per-pixel pole coverage [64, 64] (0..1) of a CartPole frame [64, 64, 3], host."""
    w = _W - np.asarray(frame, np.float32)
    a = (w @ _D) / (_D @ _D)  # position on the white -> tan line
    resid = np.linalg.norm(w - a[..., None] * _D, axis=-1)
    # Keep colours whose offset from white points at tan: greys (23 deg away), black,
    # the blue-grey axle and their mixes are rejected; the slack absorbs mild noise.
    on_line = resid < 0.25 * np.linalg.norm(w, axis=-1) + 15.0
    return np.where(on_line, np.clip(a, 0.0, 1.0), 0.0)


def pole_extent_px(frame: np.ndarray) -> float:
    """Pole length (~40 L px) of a CartPole frame [64, 64, 3], host-side.

    Rows of the largest pole-coloured blob count min(1, coverage / pole width) each, so
    interior rows are immune to noise and anti-aliasing and only the tip is fractional;
    a line fit of the blob undoes the tilt (meant for |theta| < ~1 rad). Rows from the
    cart top down are skipped and AXLE_HIDDEN_PX added back. Saturates when the pole
    leaves the frame (~47 px).
    """
    a = pole_alpha(frame)
    a[POLE_ROW_MAX:] = 0.0
    a = np.where(a >= 0.05, a, 0.0)  # drop faint colour noise
    # Blobs of clear pole pixels grown by 1 px: bridges noise gaps, takes in the AA rim.
    grown = scipy.ndimage.binary_dilation(a >= 0.3, np.ones((3, 3)))
    labels, n = scipy.ndimage.label(grown)
    if n == 0:
        return 0.0
    mass = scipy.ndimage.sum(a, labels, index=np.arange(1, n + 1))
    a = np.where(labels == 1 + int(np.argmax(mass)), a, 0.0)
    rows = a.sum(1)
    xc = SQUASH * (np.arange(SIZE) + 0.5)  # columns in vertical-px units
    full = rows >= 0.5 * POLE_AREA_PER_PX
    slope = 0.0
    if full.sum() >= 3:
        r = np.nonzero(full)[0] + 0.5
        cx = (a[full] * xc).sum(1) / rows[full]
        slope = float(np.clip(np.polyfit(r, cx, 1)[0], -2.0, 2.0))
    cos = 1.0 / np.sqrt(1.0 + slope**2)
    # 0.85: a noisy or blurred interior row still counts as one full row.
    ext = np.minimum(1.0, rows * cos / (0.85 * POLE_AREA_PER_PX)).sum() / cos
    return float(ext + AXLE_HIDDEN_PX)
