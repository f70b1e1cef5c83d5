"""Time-domain passivity (the ``tdpa`` architecture): the observer, the controller, and a channel kept passive."""

from __future__ import annotations

import numpy as np

from common.config import from_dict
from common.coupling.passivity import E_IN, E_OUT, account, damping_gain, excess
from common.sim.lockstep import simulate
from common.sim.result import SimResult

HAND = {"model": "spring-damper", "offset": [0.0, 0.0], "amplitude": [0.0, 0.0]}


def _run(arch: str, delay: dict | None = None) -> SimResult:
    ch = {"m2s": {"delay": delay}, "s2m": {"delay": delay}} if delay else {}
    coupling = {"architecture": arch, "environment": "viscous", "human": HAND}
    return simulate(from_dict({"sim": {"duration": 10.0}, "coupling": coupling, "channel": ch}), "anfis-dob", seed=1)


def _channel_energy(r: SimResult) -> np.ndarray:
    """Energy into the channel so far [J]: -F . dx_m at the master port plus f_e . dx_c at the slave's."""
    p_m = -np.sum(r.master["f_coupling"] * r.master["dx"], axis=1)
    p_s = np.sum(r.slave["f_coupling"] * r.slave["dxd"], axis=1)
    return np.cumsum(p_m + p_s) * 1e-3


def test_the_observer_and_controller_kernels() -> None:
    s = np.zeros(2)
    account(s, 0, 2.0, 0.5)  # 1 J in
    account(s, 0, -1.0, 0.5)  # 0.5 J out
    assert s[E_IN] == 1.0 and s[E_OUT] == 0.5
    assert excess(s, 0, 3.0, 0.1, 0.0) == 0.0  # taking energy in is always allowed
    assert excess(s, 0, -1.0, 0.1, 1.0) == 0.0  # 0.1 J out, 0.5 J still allowed
    assert excess(s, 0, -10.0, 0.1, 1.0) == 0.5  # 1 J out, 0.5 allowed: 0.5 J too much
    assert excess(s, 0, -1.0, 0.1, 0.2) == 0.1  # the other side put in less than was taken: nothing allowed
    assert (
        damping_gain(0.5, 4.0, 0.1) == 1.25
        and damping_gain(0.0, 4.0, 0.1) == 0.0
        and damping_gain(1.0, 0.0, 0.1) == 0.0
    )


def test_tdpa_keeps_the_channel_passive_where_position_force_is_not() -> None:
    for delay in (None, {"mean": 0.3}):
        pf, tdpa = _run("position-force", delay), _run("tdpa", delay)
        assert not pf.diverged and not tdpa.diverged
        assert _channel_energy(pf).min() < -1e-3, delay  # position-force gives out energy it never took in
        e = _channel_energy(tdpa)
        assert e.min() >= -1e-12 and e[-1] > 0.0, delay
        assert np.any(tdpa.slave["pc"] > 0.0)  # the controller had to act
        assert not np.any(pf.slave["pc"]) and not np.any(pf.master["energy"])  # and exists only under tdpa


def test_each_port_puts_out_no_more_than_the_other_port_put_in() -> None:
    r = _run("tdpa", {"model": "constant", "mean": 0.1})
    em, es = r.master["energy"], r.slave["energy"]
    # The energy a port has received word of was sent at least 100 ticks (0.1 s) earlier.
    assert np.all(em[100:, E_OUT] <= es[:-100, E_IN] + 1e-12)
    assert np.all(es[100:, E_OUT] <= em[:-100, E_IN] + 1e-12)
    assert not np.any(em[:100, E_OUT]) and not np.any(es[:100, E_OUT])  # nothing out before anything arrived
    assert np.all(np.diff(em, axis=0) >= 0.0) and np.all(np.diff(es, axis=0) >= 0.0)
