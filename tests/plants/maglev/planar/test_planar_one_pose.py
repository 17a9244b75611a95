"""The planar schedule's one-pose forms against its batched forms, bit for bit.

``weights``, ``active``, ``contains``, ``contains_at`` and ``active_at`` of one pose take
their own float path (plants/maglev/planar/schedule.py); the batched path (k > 1) is the
independent code they must equal exactly, on random poses, at the stroke's edges and
corners and with rotation.
"""

from __future__ import annotations

import numpy as np

from allocator.errors import OutOfDomain
from plants.maglev.planar.actuator import PlanarMaglevActuator


def _poses() -> np.ndarray:
    sch = PlanarMaglevActuator().schedule()
    (x0, x1), (y0, y1) = sch.stroke
    lim = sch.params.max_rotation
    rng = np.random.default_rng(11)
    n = 200
    flat = np.column_stack(
        [
            rng.uniform(x0, x1, n),
            rng.uniform(y0, y1, n),
            rng.uniform(2e-4, 1e-2, n),
            np.zeros((n, 3)),
        ]
    )
    turned = flat.copy()
    turned[:, 3:6] = rng.uniform(-lim, lim, (n, 3))
    edges = turned.copy()
    edges[:, 0] = rng.choice([x0, x1, 0.0], n)
    edges[:, 1] = rng.choice([y0, y1, 0.0], n)
    edges[::2, 3:6] = rng.choice([-lim, 0.0, lim], (n // 2 + n % 2, 3))
    edges[1::4, 3:6] = 0.0
    every = np.concatenate([flat, turned, edges])
    model = PlanarMaglevActuator().model
    keep = []  # inside the model's domain (a low gap with rotation touches the stator)
    for j in range(every.shape[0]):
        try:
            model.check_poses(every[j : j + 1])
        except OutOfDomain:
            continue
        keep.append(j)
    assert len(keep) > 450
    return every[keep]


def test_one_pose_equals_the_batch_exactly() -> None:
    sch = PlanarMaglevActuator().schedule()
    poses = _poses()
    d_all = sch.weights(poses)
    coils, d = sch.active(poses)
    inside = sch.contains(poses)
    assert inside.all()
    for j in range(poses.shape[0]):
        q = poses[j : j + 1]
        t = tuple(q[0].tolist())
        assert sch.weights(q)[0].tobytes() == d_all[j].tobytes()
        c1, d1 = sch.active(q)
        assert c1.dtype == coils.dtype
        assert c1[0].tolist() == coils[j].tolist()
        assert d1[0].tobytes() == d[j].tobytes()
        assert sch.active_at(t) == (tuple(coils[j].tolist()), d[j].tolist())
        assert sch.contains_at(t) is True and bool(sch.contains(q)[0])


def test_one_pose_contains_at_the_edges() -> None:
    sch = PlanarMaglevActuator().schedule()
    (x0, x1), (y0, y1) = sch.stroke
    lim = sch.params.max_rotation
    tiny = 1e-9
    cases = [
        (x0, y0, 1e-3, 0.0, 0.0, 0.0),
        (x1, y1, 1e-2, lim, -lim, lim),
        (x1 + tiny, 0.0, 1e-3, 0.0, 0.0, 0.0),
        (0.0, y0 - tiny, 1e-3, 0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (0.0, 0.0, 1e-2 + tiny, 0.0, 0.0, 0.0),
        (0.0, 0.0, 1e-3, 0.0, lim * (1 + 1e-9), 0.0),
        (0.0, 0.0, 1e-3, -0.0, -0.0, -0.0),
    ]
    for t in cases:
        want = bool(sch.contains(np.array([t]))[0])
        assert sch.contains_at(t) is want
        assert sch.contains_at(list(t)) is want  # the checked (non-tuple) path
