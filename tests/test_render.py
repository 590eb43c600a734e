"""Behaviour of envs/render.py: shapes, jit/vmap, state -> pixels, pole_extent_px."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import render as R

cartpole = jax.jit(R.cartpole_frame)
walker = jax.jit(R.walker_frame)
_PALETTE = np.array([R.WHITE, R.BLACK, R.POLE_RGB, R.AXLE_RGB], np.float32)


def _cp(x=0.0, theta=0.0, length=0.5) -> np.ndarray:
    return np.asarray(cartpole(jnp.float32(x), jnp.float32(theta), jnp.float32(length)))


def _tan_mask(frame: np.ndarray) -> np.ndarray:
    """Pixels whose nearest gym palette colour is the pole's tan."""
    d = np.linalg.norm(frame.astype(np.float32)[..., None, :] - _PALETTE, axis=-1)
    return d.argmin(-1) == 2


def _cart_cols(frame: np.ndarray) -> float:
    """Mean column of dark pixels, the track row excluded."""
    dark = frame.astype(np.float32).sum(-1) < 200
    dark[int(R.TRACK_V)] = False
    return float(np.nonzero(dark)[1].mean())


def _standing_walker(x0: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """7 capsules of dm_control's walker standing, torso centred at (x0, 1.3)."""
    caps = [
        ((0.0, 1.0), (0.0, 1.6), 0.07),  # torso
        ((0.0, 1.0), (0.0, 0.55), 0.05),  # right thigh, leg, foot
        ((0.0, 0.55), (0.0, 0.05), 0.04),
        ((-0.04, 0.05), (0.16, 0.05), 0.05),
        ((0.0, 1.0), (0.15, 0.58), 0.05),  # left thigh, leg, foot (knee forward)
        ((0.15, 0.58), (0.0, 0.05), 0.04),
        ((-0.04, 0.05), (0.16, 0.05), 0.05),
    ]
    a = np.array([c[0] for c in caps], np.float32) + np.float32([x0, 0.0])
    b = np.array([c[1] for c in caps], np.float32) + np.float32([x0, 0.0])
    return a, b, np.array([c[2] for c in caps], np.float32)


def _body_mask(frame: np.ndarray) -> np.ndarray:
    """Tan body pixels: red well above blue (sky and floor are blue-dominant)."""
    f = frame.astype(np.int32)
    return f[..., 0] > f[..., 2] + 20


def test_dtype_shape_jit_and_vmap():
    xs = np.linspace(-1.5, 1.5, 8, dtype=np.float32)
    ths = np.linspace(-0.2, 0.2, 8, dtype=np.float32)
    ls = np.linspace(0.1, 1.0, 8, dtype=np.float32)
    batch = np.asarray(jax.jit(jax.vmap(R.cartpole_frame))(xs, ths, ls))
    assert batch.shape == (8, 64, 64, 3) and batch.dtype == np.uint8
    for i in range(8):
        one = _cp(xs[i], ths[i], ls[i])
        assert one.shape == (64, 64, 3) and one.dtype == np.uint8
        assert np.abs(one.astype(int) - batch[i]).max() <= 1

    a, b, r = _standing_walker()
    dx = np.linspace(-1.0, 1.0, 8, dtype=np.float32)
    sa = a[None] + np.stack([dx, 0 * dx], -1)[:, None]
    sb = b[None] + np.stack([dx, 0 * dx], -1)[:, None]
    cams = 0.5 * dx  # the walker drifts in frame, so each frame differs
    batch = np.asarray(
        jax.jit(jax.vmap(R.walker_frame))(sa, sb, np.tile(r, (8, 1)), cams)
    )
    assert batch.shape == (8, 64, 64, 3) and batch.dtype == np.uint8
    for i in range(8):
        one = np.asarray(walker(sa[i], sb[i], r, cams[i]))
        assert one.shape == (64, 64, 3) and one.dtype == np.uint8
        assert np.abs(one.astype(int) - batch[i]).max() <= 1
    assert len({batch[i].tobytes() for i in range(8)}) == 8


def test_cartpole_look():
    f = _cp(0.3, 0.0, 0.5)
    assert (f[2] == 255).all()  # white background
    assert (f[int(R.TRACK_V)] < 10).all()  # black track line across row 48
    assert _tan_mask(f).sum() >= 10  # a visible tan pole
    # Cart about 5x5 px of black (track row excluded).
    dark = f.astype(int).sum(-1) < 200
    dark[int(R.TRACK_V)] = False
    rows, cols = np.nonzero(dark)
    assert (
        4 <= cols.max() - cols.min() + 1 <= 7 and 4 <= rows.max() - rows.min() + 1 <= 6
    )


def test_theta_moves_pole():
    left, right = _tan_mask(_cp(0.0, -0.2)), _tan_mask(_cp(0.0, 0.2))
    assert np.nonzero(right)[1].mean() > np.nonzero(left)[1].mean() + 1.0


@pytest.mark.parametrize("x", [0.0, 0.37, -1.2])
def test_length_sets_pole_extent(x):
    ext = []
    for length in (0.1, 0.5, 1.0):
        rows = np.nonzero(_tan_mask(_cp(x, 0.0, length)).any(1))[0]
        ext.append(rows.max() - rows.min() + 1)
        # The axle and cart hide ~2 px of the 40 L px pole, as in gym's image.
        assert abs(ext[-1] - 40 * length) <= 2, (length, ext)
    assert ext[0] < ext[1] < ext[2]


def test_x_moves_cart():
    c0, c1 = _cart_cols(_cp(-1.0)), _cart_cols(_cp(0.5))
    assert c1 - c0 == pytest.approx(1.5 * R.CART_PX_PER_M, abs=0.6)


def test_pole_extent_px_exact_and_monotone():
    lengths = (0.1, 0.25, 0.5, 0.75, 1.0)
    for x in (0.0, 0.41, -1.3):
        ext = [R.pole_extent_px(_cp(x, 0.0, length)) for length in lengths]
        for length, e in zip(lengths, ext, strict=True):
            assert e == pytest.approx(40 * length, abs=1.0), (x, length, e)
        assert np.all(np.diff(ext) > 0)
    # Tilted within the episode limit (0.21 rad), and with colour noise.
    rng = np.random.default_rng(0)
    for theta in (-0.2, 0.15):
        f = _cp(0.2, theta, 0.6)
        assert R.pole_extent_px(f) == pytest.approx(24.0, abs=1.0)
        noisy = np.clip(f + rng.normal(0.0, 8.0, f.shape), 0, 255).astype(np.uint8)
        assert R.pole_extent_px(noisy) == pytest.approx(24.0, abs=1.0)
    assert R.pole_extent_px(np.full((64, 64, 3), 255, np.uint8)) == 0.0


def test_walker_capsule_motion_changes_pixels():
    a, b, r = _standing_walker()
    f0 = np.asarray(walker(a, b, r, 0.0))
    a2, b2 = a.copy(), b.copy()
    a2[0, 0] += 0.4  # lean the torso forward
    b2[0, 0] += 0.4
    f1 = np.asarray(walker(a2, b2, r, 0.0))
    changed = np.abs(f0.astype(int) - f1).sum(-1) > 30
    assert changed.sum() > 10
    # The change lies in the torso's band of rows (z 0.93..1.67) only.
    rows = np.nonzero(changed.any(1))[0]
    z = R.VIEW_Z[1] - (rows + 0.5) / R.WALKER_PX_PER_M_Z
    assert z.min() > 0.85 and z.max() < 1.75
    # The old torso place went to background, the new one to body.
    gained = _body_mask(f1) & ~_body_mask(f0)
    lost = _body_mask(f0) & ~_body_mask(f1)
    assert np.nonzero(gained)[1].mean() > np.nonzero(lost)[1].mean() + 4


def test_walker_camera_tracking_and_floor_scroll():
    a, b, r = _standing_walker()
    f0 = np.asarray(walker(a, b, r, 0.0))
    dx = np.float32(0.625)  # exact in float32, so body pixels match exactly
    shift = np.float32([dx, 0.0])
    f1 = np.asarray(walker(a + shift, b + shift, r, dx))
    m0, m1 = _body_mask(f0), _body_mask(f1)
    assert m0.sum() > 100 and (m0 == m1).all()
    assert np.abs(f0[m0].astype(int) - f1[m1]).max() <= 1
    floor = slice(64 - 6, 64)  # rows below the horizon, away from the feet
    assert np.abs(f0[floor].astype(int) - f1[floor]).max() > 30  # texture moved
    # The texture is world-fixed with a 2-tile period: a camera shift of one period
    # restores it.
    period = np.float32(2 * R.FLOOR_TILE)
    f2 = np.asarray(walker(a, b, r, period))
    assert np.abs(f0[floor].astype(int) - f2[floor]).max() <= 2
