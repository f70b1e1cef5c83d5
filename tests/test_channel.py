"""The channel's impairment models, each against its definition (tc-netem as the reference)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from common.config import ConfigError, from_dict
from common.net.codec import KIND_MASTER, CodecError, StateMsg, decode, encode
from common.net.delays import ERF_ONE, DelayParams, draw_delay, standard_pareto
from common.net.link import LinkModel, LinkParams
from common.runtime.configfile import load, read_delay_trace
from common.sim.simlink import SimLink

N = 20_000


def _delays(p: DelayParams, n: int = N, seed: int = 7, dt: float = 1e-3) -> np.ndarray:
    m, rng = LinkModel(LinkParams(delay=p)), np.random.default_rng(seed)
    return np.array([m.draw_delay(k * dt, rng) for k in range(n)])


def _fates(params: LinkParams, n: int = N, seed: int = 3, dt: float = 1e-3, packet: bytes = b"x" * 140):
    m, rng = LinkModel(params), np.random.default_rng(seed)
    return [m.fate(packet, k * dt, rng) for k in range(n)]


def _runs(flags: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in a boolean sequence."""
    padded = np.concatenate([[False], flags, [False]]).astype(int)
    d = np.diff(padded)
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


# ------------------------------------------------------------------ delay laws


def test_default_delay_is_abs_normal_by_ks_test() -> None:
    d = _delays(DelayParams())
    assert stats.kstest(d, stats.foldnorm(10.0, scale=0.01).cdf).pvalue > 0.01
    assert d.mean() == pytest.approx(0.1, abs=5e-4) and d.std() == pytest.approx(0.01, abs=5e-4)
    assert np.all(d >= 0)


def test_ks_test_would_catch_a_wrong_law() -> None:
    assert stats.kstest(_delays(DelayParams(mean=0.11)), stats.foldnorm(10.0, scale=0.01).cdf).pvalue < 1e-6


@pytest.mark.parametrize(
    "p",
    [
        DelayParams(model="uniform", low=0.05, high=0.15),
        DelayParams(model="truncnormal", mean=0.1, std=0.05, low=0.08, high=0.2),
        DelayParams(mean=0.005, std=0.01),  # |X| folds a lot of mass here
    ],
)
def test_closed_form_laws_match_their_distribution(p: DelayParams) -> None:
    assert stats.kstest(_delays(p), p.distribution().cdf).pvalue > 0.01


@pytest.mark.parametrize(
    "p",
    [
        DelayParams(),
        DelayParams(mean=0.05, std=0.01),
        DelayParams(mean=0.005, std=0.01),
        DelayParams(mean=0.0, std=0.02),
    ],
)
def test_normal_law_cdf_is_scipys_foldnorm_bit_for_bit(p: DelayParams) -> None:
    """The metrics' closed-form cdf of |N(mean, std)| gives scipy's foldnorm values exactly,
    edges included (0 and below, +inf, NaN)."""
    x = np.concatenate([np.abs(np.random.default_rng(5).normal(p.mean, p.std, 20_000)),
                        [0.0, -0.0, -1e-3, 1e-300, 5e-324, 1e3, np.inf, -np.inf, np.nan]])  # fmt: skip
    mine, ref = p.cdf()(x), p.distribution().cdf(x)
    assert np.array_equal(mine, ref, equal_nan=True)
    assert np.isnan(mine[-1]) and mine[-3] == 1.0 and mine[-2] == 0.0


def test_erf_is_exactly_one_from_where_the_cdf_stops_evaluating_it() -> None:
    """``foldnorm_cdf`` takes the mirror term erf(u) as 1 for u >= ERF_ONE: scipy's erf must
    give exactly 1.0 there (and is below 1 a little earlier, so the bound is not vacuous)."""
    from scipy import special

    u = np.concatenate([np.linspace(ERF_ONE, 40.0, 200_001), [1e3, 1e300, np.inf]])
    assert np.all(special.erf(u) == 1.0)
    assert special.erf(5.9) < 1.0


def test_law_cdf_is_the_distributions_where_no_closed_form_is_kept() -> None:
    x = np.linspace(0.0, 0.3, 101)
    for p in (DelayParams(model="uniform", low=0.05, high=0.15), DelayParams(model="truncnormal", low=0.08)):
        assert np.array_equal(p.cdf()(x), p.distribution().cdf(x))
    assert DelayParams(model="constant").cdf() is None and DelayParams(correlation=0.5).cdf() is None


def test_pareto_is_a_shifted_scaled_pareto() -> None:
    p = DelayParams(model="pareto", mean=0.1, std=0.01, pareto_shape=3.0)
    b = p.pareto_shape
    mu, sd = b / (b - 1), 1 / (b - 1) * math.sqrt(b / (b - 2))
    law = stats.pareto(b, loc=p.mean - p.std * mu / sd, scale=p.std / sd)
    d = _delays(p)
    assert stats.kstest(d, law.cdf).pvalue > 0.01
    assert d.mean() == pytest.approx(0.1, abs=5e-4)
    assert stats.skew(d) > 2.0  # the heavy right tail


def test_standard_pareto_is_standardized() -> None:
    u = np.random.default_rng(1).random(400_000)
    z = np.array([standard_pareto(x, 4.5) for x in u])
    assert z.mean() == pytest.approx(0.0, abs=0.01) and z.std() == pytest.approx(1.0, abs=0.03)


def test_paretonormal_has_the_configured_mean_and_a_right_tail() -> None:
    d = _delays(DelayParams(model="paretonormal", mean=0.1, std=0.01, pareto_shape=4.0), n=100_000)
    assert d.mean() == pytest.approx(0.1, abs=3e-4)
    assert d.std() == pytest.approx(0.01, rel=0.1)
    assert stats.skew(d) > 0.5


def test_correlation_smooths_like_netem() -> None:
    plain = _delays(DelayParams(model="uniform", low=0.05, high=0.15))
    smooth = _delays(DelayParams(model="uniform", low=0.05, high=0.15, correlation=0.9))
    lag1 = lambda x: np.corrcoef(x[:-1], x[1:])[0, 1]  # noqa: E731
    assert abs(lag1(plain)) < 0.03 and lag1(smooth) > 0.8
    assert smooth.std() < 0.5 * plain.std()  # "correlation near 100 % cancels jitter"
    assert smooth.mean() == pytest.approx(0.1, abs=2e-3)


def test_ou_delay_is_stationary_with_a_bounded_rate_and_keeps_order() -> None:
    p = DelayParams(model="ou", mean=0.1, std=0.01, ou_tau=0.05, max_rate=0.5)
    dt = 1e-3
    d = _delays(p, n=400_000, dt=dt)
    assert d.mean() == pytest.approx(0.1, abs=1e-3)
    assert d.std() == pytest.approx(0.01, rel=0.15)
    assert np.max(np.abs(np.diff(d))) <= p.max_rate * dt + 1e-12  # dT/dt <= d < 1
    due = np.arange(len(d)) * dt + d
    assert np.all(np.diff(due) > 0)  # a rate bound < 1 means no packet overtakes another
    lag = int(p.ou_tau / dt)  # critically damped: rho(tau) = 2/e
    assert np.corrcoef(d[:-lag], d[lag:])[0, 1] == pytest.approx(2 / math.e, abs=0.08)


def test_ou_rate_bound_is_enforced_when_it_binds() -> None:
    p = DelayParams(model="ou", mean=0.1, std=0.05, ou_tau=0.01, max_rate=0.1)
    d = _delays(p, n=20_000)
    assert np.max(np.abs(np.diff(d))) <= 0.1 * 1e-3 + 1e-12


def test_trace_replays_in_order_and_loops(tmp_path: Path) -> None:
    f = tmp_path / "delays.txt"
    f.write_text("# measured\n0.1\n0.2, extra column\n\n0.15\n")
    trace = read_delay_trace(str(f))
    assert list(trace) == [0.1, 0.2, 0.15]
    m, rng = LinkModel(LinkParams(delay=DelayParams(model="trace", trace_file=str(f))), trace), np.random.default_rng(0)
    assert [m.draw_delay(0.0, rng) for _ in range(5)] == [0.1, 0.2, 0.15, 0.1, 0.2]
    once = LinkModel(LinkParams(delay=DelayParams(model="trace", trace_file=str(f), trace_loop=False)), trace)
    assert [once.draw_delay(0.0, rng) for _ in range(5)] == [0.1, 0.2, 0.15, 0.15, 0.15]


def test_bad_trace_files_are_explained(tmp_path: Path) -> None:
    bad = tmp_path / "bad.txt"
    bad.write_text("0.1\nabc\n")
    with pytest.raises(ValueError, match=r"bad.txt:2: not a delay"):
        read_delay_trace(str(bad))
    cfg, nope = tmp_path / "trace.toml", tmp_path / "nope"
    cfg.write_text(f'[channel.m2s.delay]\nmodel = "trace"\ntrace_file = "{nope}"\n')
    with pytest.raises(ConfigError, match=r"channel\.m2s\.delay\.trace_file: cannot read"):
        load(cfg)
    with pytest.raises(ConfigError, match=r"channel\.m2s\.delay\.trace_file: cannot read"):
        load(None, ["channel.m2s.delay.model=trace", f"channel.m2s.delay.trace_file={nope}"])


# ------------------------------------------------------------------ loss


def test_bernoulli_loss_and_its_correlation() -> None:
    plain = np.array([f.dropped == "loss" for f in _fates(LinkParams(loss=0.2))])
    corr = np.array([f.dropped == "loss" for f in _fates(LinkParams(loss=0.2, loss_correlation=0.6), n=100_000)])
    assert plain.mean() == pytest.approx(0.2, abs=0.01)
    assert _runs(plain).mean() == pytest.approx(1 / 0.8, abs=0.05)  # geometric bursts
    assert corr.mean() == pytest.approx(0.2, abs=0.01)  # the correlation keeps the rate
    assert _runs(corr).mean() == pytest.approx(1 / (0.8 * 0.4), rel=0.05)  # P(stay lost) = p + rho (1 - p)
    assert np.corrcoef(corr[:-1], corr[1:])[0, 1] == pytest.approx(0.6, abs=0.02)


def test_gilbert_elliott_bursts_match_the_chain() -> None:
    p, r = 0.02, 0.25
    lost = np.array([f.dropped == "loss" for f in _fates(
        LinkParams(loss_model="gilbert_elliott", ge_p=p, ge_r=r, ge_1_h=1.0, ge_1_k=0.0), n=200_000)])  # fmt: skip
    assert lost.mean() == pytest.approx(p / (p + r), rel=0.08)  # time in the bad state
    assert _runs(lost).mean() == pytest.approx(1 / r, rel=0.08)  # bad-state sojourn
    assert _runs(~lost).mean() == pytest.approx(1 / p, rel=0.1)  # good-state sojourn


def test_gilbert_elliott_partial_losses() -> None:
    lost = np.array([f.dropped == "loss" for f in _fates(
        LinkParams(loss_model="gilbert_elliott", ge_p=0.1, ge_r=0.1, ge_1_h=0.5, ge_1_k=0.02), n=200_000)])  # fmt: skip
    assert lost.mean() == pytest.approx(0.5 * 0.5 + 0.5 * 0.02, abs=0.015)


# ------------------------------------------------------------------ duplication, corruption, order, rate


def test_duplicates_have_their_own_delay() -> None:
    fates = _fates(LinkParams(duplicate=0.1))
    dup = [f for f in fates if len(f.deliveries) == 2]
    assert len(dup) / len(fates) == pytest.approx(0.1, abs=0.01)
    assert all(f.deliveries[1].copy and not f.deliveries[0].copy for f in dup)
    assert np.mean([f.deliveries[0].delay != f.deliveries[1].delay for f in dup]) > 0.99


def test_corruption_flips_one_bit_and_the_codec_catches_every_one() -> None:
    z = (0.0, 0.0)
    pkt = encode(StateMsg(KIND_MASTER, 7, 0.5, (1.0, 2.0), z, z, z, z, z, z, 0))
    fates = _fates(LinkParams(corrupt=0.05), packet=pkt)
    bad = [f.deliveries[0] for f in fates if f.deliveries[0].corrupted]
    assert len(bad) / len(fates) == pytest.approx(0.05, abs=0.006)
    for d in bad:
        diff = np.unpackbits(np.frombuffer(bytes(a ^ b for a, b in zip(d.data, pkt)), dtype=np.uint8)).sum()
        assert diff == 1
        with pytest.raises(CodecError):
            decode(d.data)
    assert all(f.deliveries[0].data == pkt for f in fates if not f.deliveries[0].corrupted)


def test_independent_delays_reorder_and_fifo_never_does() -> None:
    """netem.md: |N(100 ms, 10 ms)| at 1 kHz: ~83 % overtaken; FIFO: mean ~112 ms, std ~6 ms."""
    free = np.array([f.deliveries[0].due for f in _fates(LinkParams())])
    overtaken = np.mean([free[i] > free[i + 1 :].min() for i in range(0, N - 1, 10)])
    assert overtaken == pytest.approx(0.83, abs=0.03)
    fifo = _fates(LinkParams(order="fifo"))
    due = np.array([f.deliveries[0].due for f in fifo])
    assert np.all(np.diff(due) >= 0)
    delay = np.array([f.deliveries[0].delay for f in fifo])
    assert delay.mean() == pytest.approx(0.112, abs=0.003) and delay.std() == pytest.approx(0.006, abs=0.0015)


def test_rate_limit_serializes_and_queues() -> None:
    # 140 B every ms offered to a 70 kB/s link: it carries half, the queue grows, the limit drops the rest
    fates = _fates(LinkParams(delay=DelayParams(model="constant", mean=0.01), rate=70_000.0, limit=100), n=4000)
    delivered = [f for f in fates if f.dropped is None]
    assert {f.dropped for f in fates} == {None, "queue_full"}
    assert len(delivered) / len(fates) == pytest.approx(0.5, abs=0.05)
    due = np.array([f.deliveries[0].due for f in delivered])
    assert np.all(np.diff(due) >= 140 / 70_000.0 - 1e-12)  # send times chained at the line rate
    fast = _fates(LinkParams(delay=DelayParams(model="constant", mean=0.01), rate=1e6), n=100)
    assert fast[50].deliveries[0].delay == pytest.approx(0.01 + 140 / 1e6)


def test_queue_limit_counts_packets_in_flight() -> None:
    fates = _fates(LinkParams(delay=DelayParams(model="constant", mean=0.1), limit=50), n=2000)
    full = np.array([f.dropped == "queue_full" for f in fates])
    assert not full[:50].any() and full.mean() == pytest.approx(0.5, abs=0.03)


def test_fates_are_a_pure_function_of_their_inputs() -> None:
    p = LinkParams(loss=0.1, duplicate=0.1, corrupt=0.1, delay=DelayParams(model="paretonormal", correlation=0.3))
    assert _fates(p, n=500, seed=9) == _fates(p, n=500, seed=9)
    assert _fates(p, n=500, seed=9) != _fates(p, n=500, seed=10)


def test_default_draws_are_unchanged_by_the_richer_model() -> None:
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    m = LinkModel(LinkParams())
    assert [m.fate(b"p", 0.0, rng_a).deliveries[0].delay for _ in range(100)] == [
        draw_delay(DelayParams(), rng_b) for _ in range(100)
    ]


def test_simlink_releases_in_delivery_order_and_counts() -> None:
    link = SimLink(LinkParams(loss=0.05, duplicate=0.05, corrupt=0.05), np.random.default_rng(5))
    for k in range(1000):
        link.send(bytes([k % 256]) * 20, k * 1e-3)
    out = link.deliver(10.0)
    assert [at for at, _ in out] == sorted(at for at, _ in out)
    assert link.sent == 1000 and link.in_flight == 0
    assert link.delivered == link.sent - link.dropped["loss"] + link.duplicated
    assert link.corrupted > 20 and link.duplicated > 20


@pytest.mark.parametrize(
    "bad,key",
    [
        ({"channel": {"m2s": {"delay": {"mean": -0.1}}}}, "channel.m2s.delay.mean"),
        ({"channel": {"s2m": {"loss": 1.5}}}, "channel.s2m.loss"),
        ({"channel": {"m2s": {"delay": {"model": "gauss"}}}}, "channel.m2s.delay.model"),
        ({"channel": {"m2s": {"delay": {"model": "uniform", "low": 0.2, "high": 0.1}}}}, "channel.m2s.delay"),
        ({"channel": {"m2s": {"delay": {"max_rate": 1.0}}}}, "channel.m2s.delay.max_rate"),
        ({"channel": {"m2s": {"delay": {"correlation": 1.0}}}}, "channel.m2s.delay.correlation"),
        ({"channel": {"m2s": {"delay": {"pareto_shape": 2.0}}}}, "channel.m2s.delay.pareto_shape"),
        ({"channel": {"m2s": {"delay": {"model": "trace"}}}}, "channel.m2s.delay.trace_file"),
        ({"channel": {"m2s": {"loss_model": "markov"}}}, "channel.m2s.loss_model"),
        ({"channel": {"m2s": {"ge_r": -0.1}}}, "channel.m2s.ge_r"),
        ({"channel": {"m2s": {"order": "sorted"}}}, "channel.m2s.order"),
        ({"channel": {"m2s": {"rate": -1.0}}}, "channel.m2s.rate"),
        ({"channel": {"m2s": {"limit": -1}}}, "channel.m2s.limit"),
    ],
)
def test_bad_channel_config_names_the_key(bad: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        from_dict(bad)
