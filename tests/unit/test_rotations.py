"""attitude_from_acc (the flatness attitude of every reference row, at every guidance post):
body z along the specific force, the heading its yaw, unit quaternions with w >= 0; the rows that
need a fallback (free fall or a specific force under 1e-6: no body z from it; the force along the
heading: no y axis from the cross product) and the tilts or headings past 90 degrees (a Shepperd
candidate other than w) give each row the value it has alone, bit for bit, so the shortcuts for
batches that need none (a near-level flight with |yaw| < 90 degrees) change no row."""

from __future__ import annotations

import numpy as np

from harness.core import attitude_from_acc, quat_to_rot

G = 9.81


def _rows() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(4)
    acc = rng.normal(size=(40, 3)) * 3.0
    yaw = rng.normal(size=40) * 2.0
    yaw[0] = 0.3  # the first row from w, the batch from every candidate
    acc[5] = [0.0, 0.0, -G]  # free fall
    acc[6] = [5e-7, 0.0, -G]  # a specific force under 1e-6: level, as in free fall
    acc[9] = [40.0 * np.cos(yaw[9]), 40.0 * np.sin(yaw[9]), -G]  # the force along the heading
    acc[14] = [0.5, -0.3, -4.0 * G]  # upside down
    acc[21] = [30.0, 2.0, -G]  # on its side
    return acc, yaw


def _alone(acc: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Each row's attitude computed by itself."""
    return np.stack([attitude_from_acc(a, y, G) for a, y in zip(acc, yaw, strict=True)])


def test_each_row_has_the_value_it_has_alone() -> None:
    acc, yaw = _rows()
    batch = attitude_from_acc(acc, yaw, G)
    assert batch.tobytes() == _alone(acc, yaw).tobytes()
    regular = np.delete(np.arange(40), [5, 6, 9, 14, 21])  # a batch that needs no fallback
    assert attitude_from_acc(acc[regular], yaw[regular], G).tobytes() == batch[regular].tobytes()


def _near_level() -> tuple[np.ndarray, np.ndarray]:
    """A flight's reference: small accelerations, headings within 90 degrees (every row from w)."""
    rng = np.random.default_rng(8)
    return rng.normal(size=(21, 3)) * 2.0, rng.uniform(-1.5, 1.5, size=21)


def test_a_near_level_batch_is_each_row_alone() -> None:
    acc, yaw = _near_level()
    batch = attitude_from_acc(acc, yaw, G)
    assert (np.abs(batch[:, :1]) >= np.abs(batch[:, 1:])).all()  # w the largest: Shepperd's w candidate
    assert batch.tobytes() == _alone(acc, yaw).tobytes()
    _check_geometry(acc, yaw, batch)


def test_body_z_along_the_force_and_the_heading_its_yaw() -> None:
    acc, yaw = _rows()
    _check_geometry(acc, yaw, attitude_from_acc(acc, yaw, G))


def _check_geometry(acc: np.ndarray, yaw: np.ndarray, q: np.ndarray) -> None:
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0) and (q[:, 0] >= 0).all()
    for i, (a, y) in enumerate(zip(acc, yaw, strict=True)):
        r = quat_to_rot(q[i])
        f = a + np.array([0.0, 0.0, G])
        if np.linalg.norm(f) <= 1e-6:  # no specific force: level, at its yaw
            assert np.allclose(r[:, 2], [0.0, 0.0, 1.0])
            assert np.allclose(r[:2, 0], [np.cos(y), np.sin(y)])
            continue
        assert np.allclose(r[:, 2], f / np.linalg.norm(f))
        heading = np.array([np.cos(y), np.sin(y), 0.0])
        if np.linalg.norm(np.cross(f / np.linalg.norm(f), heading)) <= 1e-6:  # body z along the heading: fallback y
            assert np.allclose(r[:, 1], [-np.sin(y), np.cos(y), 0.0])
            continue
        # body y across the heading, body x forward along it
        assert abs(r[:, 1] @ heading) < 1e-9 and r[:, 0] @ heading > 0.0
