"""The channel's impairment model and the delays the simulator actually applied."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from common.channel import DelayParams, LinkParams, draw_delay, impair
from common.config import ConfigError, from_dict
from common.link import SimLink


def _draws(p: DelayParams, n: int = 20_000, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([draw_delay(p, rng) for _ in range(n)])


def test_default_delay_is_abs_normal_by_ks_test() -> None:
    d = _draws(DelayParams())
    res = stats.kstest(d, stats.foldnorm(0.1 / 0.01, scale=0.01).cdf)
    assert res.pvalue > 0.01, res
    assert d.mean() == pytest.approx(0.1, abs=5e-4)
    assert d.std() == pytest.approx(0.01, abs=5e-4)
    assert np.all(d >= 0)


def test_ks_test_would_catch_a_wrong_law() -> None:
    d = _draws(DelayParams(mean=0.11))
    assert stats.kstest(d, stats.foldnorm(10.0, scale=0.01).cdf).pvalue < 1e-6


@pytest.mark.parametrize(
    "p",
    [
        DelayParams(model="uniform", low=0.05, high=0.15),
        DelayParams(model="truncnormal", mean=0.1, std=0.05, low=0.08, high=0.2),
        DelayParams(mean=0.005, std=0.01),  # |X| folds a lot of mass here
    ],
)
def test_other_delay_laws_match_their_distribution(p: DelayParams) -> None:
    d = _draws(p)
    assert stats.kstest(d, p.distribution().cdf).pvalue > 0.01


def test_constant_delay_and_bernoulli_loss() -> None:
    rng = np.random.default_rng(3)
    params = LinkParams(delay=DelayParams(model="constant", mean=0.05), loss=0.2)
    fates = [impair(b"x", 1.0, rng, params) for _ in range(20_000)]
    lost = sum(f is None for f in fates) / len(fates)
    assert lost == pytest.approx(0.2, abs=0.01)
    assert {f for f in fates if f is not None} == {1.05}


def test_impair_is_a_pure_function_of_its_arguments() -> None:
    a = [impair(b"p", 0.5, np.random.default_rng(11), LinkParams()) for _ in range(3)]
    assert a[0] == a[1] == a[2]


def test_simlink_releases_in_delivery_order_and_counts() -> None:
    link = SimLink(LinkParams(), np.random.default_rng(5))
    for k in range(1000):
        link.send(bytes([k % 256]), k * 1e-3)
    out = link.deliver(10.0)
    times = [at for at, _ in out]
    assert times == sorted(times)
    assert link.sent == link.delivered == 1000 and link.in_flight == 0
    assert len(link.delays) == 1000


@pytest.mark.parametrize(
    "bad,key",
    [
        ({"channel": {"m2s": {"delay": {"mean": -0.1}}}}, "channel.m2s.delay.mean"),
        ({"channel": {"s2m": {"loss": 1.5}}}, "channel.s2m.loss"),
        ({"channel": {"m2s": {"delay": {"model": "gauss"}}}}, "channel.m2s.delay.model"),
        ({"channel": {"m2s": {"delay": {"model": "uniform", "low": 0.2, "high": 0.1}}}}, "channel.m2s.delay"),
    ],
)
def test_bad_channel_config_names_the_key(bad: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        from_dict(bad)
