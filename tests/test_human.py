"""The operator model: the paper's open-loop f_h(t), or a spring-damper hand pulling toward the plan."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError, from_dict
from common.coupling.scenario import DesiredPath, desired
from common.sim.lockstep import simulate
from common.sim.metrics import rms_norm

HAND = {"model": "spring-damper", "offset": [0.0, 0.0], "amplitude": [0.0, 0.0]}


def _run(human: dict, duration: float = 4.0):
    cfg = from_dict({"sim": {"duration": duration}, "coupling": {"human": human}})
    return cfg, simulate(cfg, "anfis-dob", seed=2)


def test_the_hand_pulls_toward_the_plan_a_reaction_time_late() -> None:
    cfg, r = _run({**HAND, "stiffness": 300.0, "damping": 12.0, "reaction_s": 0.2})
    m = r.master
    path = DesiredPath(cfg.path, tuple(r.xd[0])).k
    for k in (0, 150, 199, 200, 1234, len(r.t) - 1):
        xi, dxi, _ = desired(path, max(0.0, r.t[k] - 0.2))
        want = 300.0 * (np.array(xi) - m["x"][k]) + 12.0 * (np.array(dxi) - m["dx"][k])
        assert np.allclose(m["f_meas"][k], want, rtol=0, atol=1e-9), k


def test_the_hand_keeps_the_master_nearer_the_plan_than_the_papers_open_loop_force() -> None:
    _, open_loop = _run({})
    _, hand = _run(HAND)
    err = [rms_norm(r.master["x"] - r.xd) for r in (open_loop, hand)]
    assert err[1] < 0.5 * err[0], err


@pytest.mark.parametrize("key,value,match", [
    ("model", "robot", r"coupling\.human\.model: must be one of 'open-loop', 'spring-damper'"),
    ("stiffness", -1.0, r"coupling\.human\.stiffness: must be >= 0"),
    ("reaction_s", -0.1, r"coupling\.human\.reaction_s: must be >= 0"),
])  # fmt: skip
def test_bad_human_config_names_the_key(key: str, value: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        from_dict({"coupling": {"human": {key: value}}})
