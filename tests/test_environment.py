"""The slave's wall: a spring-damper contact that never pulls, felt by the operator through position-force."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError, from_dict
from common.coupling.environment import wall_force
from common.sim.lockstep import simulate

WALL = ((0.0, 1.9), (0.0, -1.0), 2000.0, 20.0)  # the default: the line y = 1.9 m, free side below


def test_the_contact_pushes_along_the_normal_inside_and_never_pulls() -> None:
    assert wall_force(*WALL, (0.1, 1.8), (0.0, 0.5)) == (0.0, 0.0)  # off the wall
    assert wall_force(*WALL, (0.1, 1.91), (0.0, 0.0)) == pytest.approx((0.0, -20.0))  # 1 cm in: 2 kN/m x 1 cm
    assert wall_force(*WALL, (0.1, 1.91), (0.0, 0.5)) == pytest.approx((0.0, -30.0))  # still going in: + damping
    assert wall_force(*WALL, (0.1, 1.901), (0.0, -1.0)) == (0.0, 0.0)  # leaving fast: it would pull, so nothing
    fx, fy = wall_force((1.0, 0.0), (-0.6, -0.8), 100.0, 0.0, (1.0, 0.0 + 0.01 / 0.8), (0.0, 0.0))
    assert np.hypot(fx, fy) == pytest.approx(100.0 * 0.01) and fx / fy == pytest.approx(0.75)  # along the normal


def test_the_slave_stops_at_the_wall_and_the_master_feels_it() -> None:
    cfg = from_dict({"sim": {"duration": 20.0},
                     "coupling": {"architecture": "position-force", "environment": "wall"}})  # fmt: skip
    r = simulate(cfg, "anfis-dob", seed=1)
    assert not r.diverged
    planned = float(r.xd[:, 1].max())
    assert planned > 1.93  # the path crosses the wall by 3 cm
    assert r.slave["x"][:, 1].max() < 1.9 + 0.005  # the slave stays within 5 mm of it
    assert np.abs(r.master["f_coupling"][:, 1]).max() > 2.0  # the contact force comes back
    assert r.master["x"][:, 1].max() < planned - 0.005  # and holds the operator's arm back
    # The normal the config gives is normalized: (0, -2) is the same wall.
    cfg2 = from_dict({"sim": {"duration": 20.0}, "coupling": {"architecture": "position-force", "environment": "wall",
                                                              "wall_normal": [0.0, -2.0]}})  # fmt: skip
    assert np.array_equal(simulate(cfg2, "anfis-dob", seed=1).slave["x"], r.slave["x"])


def test_a_degenerate_wall_is_refused_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"coupling\.wall_normal: must be a nonzero vector"):
        from_dict({"coupling": {"wall_normal": [0.0, 0.0]}})
    with pytest.raises(ConfigError, match=r"coupling\.wall_stiffness: must be >= 0"):
        from_dict({"coupling": {"wall_stiffness": -1.0}})
