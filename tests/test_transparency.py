"""Lawrence transparency from a chirp, the channel's port energies and the position drift."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import signal

from common.config import ConfigError, from_dict
from common.coupling.scenario import HumanForceParams, chirp_phase
from common.sim.lockstep import simulate
from common.sim.metrics import compute, exchange
from common.sim.transparency import impedance

DT = 1e-3


def _chirp_cfg(architecture: str, **coupling: object) -> dict:
    human = {"model": "chirp", "offset": [0.0, 0.0], "amplitude": [5.0, 0.0], "chirp_f0": 0.1, "chirp_f1": 5.0,
             "chirp_s": 25.0}  # fmt: skip
    coupling = {"architecture": architecture, "environment": "viscous", "human": human, **coupling}
    return {"sim": {"duration": 25.0}, "path": {"kind": "hold"}, "coupling": coupling}


def test_the_chirp_sweeps_from_f0_to_f1_and_goes_on_at_f1() -> None:
    h = HumanForceParams(model="chirp", chirp_f0=0.2, chirp_f1=4.0, chirp_s=10.0).k

    def freq(t: float) -> float:
        return (chirp_phase(h, t + 1e-6) - chirp_phase(h, t - 1e-6)) / 2e-6 / (2 * math.pi)

    assert chirp_phase(h, 0.0) == 0.0
    assert freq(1e-6) == pytest.approx(0.2, rel=1e-4)
    assert freq(5.0) == pytest.approx(math.sqrt(0.2 * 4.0), rel=1e-4)  # geometric mid-point: a log sweep
    assert freq(10.0 - 1e-5) == pytest.approx(4.0, rel=1e-4) and freq(12.0) == pytest.approx(4.0, rel=1e-6)
    flat = HumanForceParams(model="chirp", chirp_f0=1.0, chirp_f1=1.0).k
    assert chirp_phase(flat, 0.25) == pytest.approx(0.5 * math.pi)


def test_the_estimator_recovers_a_force_driven_mass_spring_damper() -> None:
    # The master's own target impedance under a chirp force: Z = j w m + b + k / (j w).
    h = HumanForceParams(model="chirp", chirp_f0=0.1, chirp_f1=5.0, chirp_s=25.0).k
    t = np.arange(0.0, 25.0, DT)
    f = 5.0 * np.sin([chirp_phase(h, ti) for ti in t])
    m, b, k = 1.0, 10.0, 100.0
    v = signal.lsim(signal.lti([1.0, 0.0], [m, b, k]), f, t)[1]  # V / F = s / (m s^2 + b s + k)
    freq, z = impedance(f, v, DT, 0.1, 5.0)
    assert len(freq) >= 20
    w = 2 * math.pi * freq
    ratio = z / (1j * w * m + b + k / (1j * w))
    band = (freq >= 0.3) & (freq <= 4.25)
    assert np.abs(ratio[band]) == pytest.approx(np.ones(band.sum()), abs=0.03)
    assert np.degrees(np.angle(ratio[band])) == pytest.approx(np.zeros(band.sum()), abs=3.0)


def test_position_force_reflects_the_viscous_environment_at_low_frequency() -> None:
    cfg = from_dict(_chirp_cfg("position-force"))
    tr = compute(cfg, simulate(cfg, "anfis-dob", seed=1))["transparency"]
    f = np.array(tr["freq_hz"])
    # Z_e of a viscous fluid is k_fe, real, at every frequency (the sign conventions hold)
    assert tr["z_e"]["mag"] == pytest.approx([5.0] * len(f), rel=1e-3)
    assert tr["z_e"]["phase_deg"] == pytest.approx([0.0] * len(f), abs=0.1)
    low = f < 0.5  # below ~1/(4 x the round trip), the reflected impedance is the environment's
    assert np.array(tr["z_r"]["mag"])[low] == pytest.approx(np.full(low.sum(), 5.0), rel=0.1)
    # what the operator feels is dominated by the master's own target impedance K/s at low frequency
    z_t = np.array(tr["z_t"]["mag"])
    assert z_t[0] > 10 * 5.0 and tr["magnitude_error_db"] > 6.0


def test_a_passive_channel_keeps_its_energy_and_position_force_does_not() -> None:
    out = {}
    for arch in ("position-force", "wave", "tdpa"):
        cfg = from_dict(_chirp_cfg(arch))
        r = simulate(cfg, "anfis-dob", seed=1)
        out[arch] = compute(cfg, r)
        if arch == "tdpa":  # the offline port energies are the ones the passivity observers kept
            logged = sum(side["energy"][-1, 0] - side["energy"][-1, 1] for side in (r.master, r.slave))
            assert out[arch]["channel_energy_j"] == pytest.approx(logged, abs=1e-9)
    assert out["position-force"]["channel_energy_min_j"] < -1.0
    assert out["wave"]["channel_energy_min_j"] > -1e-9 and out["tdpa"]["channel_energy_min_j"] > -1e-9
    assert all(m["operator_energy_j"] > 0.0 and m["environment_energy_j"] > 0.0 for m in out.values())


def _fake(offset: float, delay: float = 0.1, rate: float = 1.0) -> SimpleNamespace:
    t = np.arange(0.0, 8.0, DT)
    xm = np.column_stack([np.sin(rate * t), np.cos(0.5 * rate * t)])
    lag = round(delay / DT)
    xs = np.vstack([np.repeat(xm[:1], lag, 0), xm[:-lag]]) + np.array([offset, 0.0])
    zero = np.zeros_like(xm)
    side = {"x": xm, "dx": zero, "dxd": zero, "f_coupling": zero, "f_meas": zero}
    return SimpleNamespace(t=t, master=side, slave={**side, "x": xs}, delays_m2s=np.full((50, 2), delay))


def test_drift_is_the_offset_left_once_the_delay_is_taken_out() -> None:
    cfg = from_dict({"coupling": {"architecture": "position-force"}})
    assert exchange(cfg, _fake(0.0))["position_drift_m"] == pytest.approx(0.0, abs=1e-12)
    assert exchange(cfg, _fake(0.003))["position_drift_m"] == pytest.approx(0.003, abs=1e-12)
    assert exchange(from_dict({"coupling": {"architecture": "pd-damping"}}), _fake(0.0))["channel_energy_j"] is None


@pytest.mark.parametrize("human,match", [
    ({"model": "chirp", "chirp_f0": 5.0, "chirp_f1": 1.0}, r"coupling\.human\.chirp_f0, chirp_f1: need 0 < chirp_f0"),
    ({"model": "chirp", "chirp_s": 0.0}, r"coupling\.human\.chirp_s: must be > 0"),
    ({"model": "sine"}, r"coupling\.human\.model: must be one of 'open-loop', 'spring-damper', 'chirp'"),
])  # fmt: skip
def test_bad_chirp_config_names_the_key(human: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        from_dict({"coupling": {"human": human}})


def test_drift_has_no_lag_under_the_paper_s_coupling_and_survives_gaps() -> None:
    fake = _fake(0.0, delay=0.0)  # the slave at the master's own position: both follow x_d(t)
    fake.slave["x"] = fake.master["x"] + np.array([0.002, 0.0])
    fake.delays_m2s[:, 1] = 0.1  # the channel's delay plays no part under paper
    assert exchange(from_dict({}), fake)["position_drift_m"] == pytest.approx(0.002, abs=1e-12)
    lagged = _fake(0.003, rate=0.1)  # slow: a tick mapped to the one before a gap is off by little
    keep = np.ones(len(lagged.t), bool)
    keep[6500:6540] = keep[7000:7003] = False  # a live run that skipped ticks, inside the scored tail
    for side in (lagged.master, lagged.slave):
        for k in side:
            side[k] = side[k][keep]
    lagged.t = lagged.t[keep]
    cfg = from_dict({"coupling": {"architecture": "position-force"}})
    # The ticks whose t - T falls in a gap take the master's tick before it (what the slave had);
    # that costs < 1e-4 here. A lag counted in samples would be 40 ms off after the first gap: ~3e-3.
    assert exchange(cfg, lagged)["position_drift_m"] == pytest.approx(0.003, abs=1e-4)


def test_the_paper_s_coupling_with_a_physical_environment_sends_the_slave_nothing() -> None:
    cfg = from_dict({"sim": {"duration": 3.0}, "coupling": {"environment": "viscous"}})
    r = simulate(cfg, "pid", seed=1)
    m = exchange(cfg, r)
    dt = cfg.sim.dt
    only_master = float(np.cumsum(-np.einsum("ij,ij->i", r.master["f_coupling"], r.master["dx"]))[-1] * dt)
    assert m["channel_energy_j"] == pytest.approx(only_master, rel=1e-9)
    assert m["environment_energy_j"] > 0.0  # the fluid took energy: not counted as the channel's


def test_the_chirp_needs_an_amplitude() -> None:
    with pytest.raises(ConfigError, match=r"coupling\.human\.amplitude: the chirp operator needs a non-zero"):
        from_dict({"coupling": {"human": {"model": "chirp", "amplitude": [0.0, 0.0]}}})
