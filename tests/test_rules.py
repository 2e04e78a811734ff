"""Tuning rules (tuner.rules) against the parallel-form constants of the literature."""

import math

import pytest

from tuner.rules import RULES, RuleGains, amigo, tyreus_luyben, ziegler_nichols


@pytest.mark.parametrize("ku,tu", [(4.0, 6.0), (0.37, 112.0)])
def test_ultimate_point_rules_in_parallel_form(ku, tu):
    # kp, ki = kp/Ti, kd = kp*Td written out: ZN PID (0.6 Ku, 1.2 Ku/Tu, 0.075 Ku Tu),
    # ZN PI (0.45 Ku, 0.54 Ku/Tu), TL PI (Ku/3.2, Ku/(7.04 Tu)), TL PID (Ku/2.2, Ku/(4.84 Tu),
    # Ku Tu/13.86)
    want = {
        ("zn", "PID"): (0.6 * ku, 1.2 * ku / tu, 0.075 * ku * tu),
        ("zn", "PI"): (0.45 * ku, 0.54 * ku / tu, 0.0),
        ("zn", "P"): (0.5 * ku, 0.0, 0.0),
        ("tl", "PI"): (ku / 3.2, ku / (7.04 * tu), 0.0),
        ("tl", "PID"): (ku / 2.2, ku / (4.84 * tu), ku * tu / 13.86),
    }
    for (rule, structure), gains in want.items():
        got = (ziegler_nichols if rule == "zn" else tyreus_luyben)(ku, tu, structure)
        assert got.structure == structure
        assert [got.kp, got.ki, got.kd] == pytest.approx(gains, rel=1e-12)


@pytest.mark.parametrize("k,tau,delay", [(2.0, 1.5, 0.5), (0.3, 0.2, 4.0)])
def test_amigo_in_normalised_time_delay(k, tau, delay):
    # Astrom & Hagglund (2006) section 7.4 in the normalised delay tn = L/(L + T)
    tn = delay / (delay + tau)
    pi = amigo(k, tau, delay, "PI")
    assert k * pi.kc == pytest.approx(0.15 + 0.35 * tau / delay - tau ** 2 / (delay + tau) ** 2,
                                      rel=1e-12)
    assert pi.ti / delay == pytest.approx(0.35 + 13 * tau ** 2 / (tau ** 2 + 12 * delay * tau
                                                                   + 7 * delay ** 2), rel=1e-12)
    pid = amigo(k, tau, delay, "PID")
    assert k * pid.kc == pytest.approx(0.2 + 0.45 * (1 - tn) / tn, rel=1e-12)
    assert pid.ti / delay == pytest.approx((0.4 + 0.8 * (1 - tn) / tn) / (1 + 0.1 * (1 - tn) / tn),
                                           rel=1e-12)
    assert pid.td / delay == pytest.approx(0.5 * (1 - tn) / (0.3 * tn + (1 - tn)), rel=1e-12)
    assert pid.gains == {"kp": pid.kc, "ki": pid.kc / pid.ti, "kd": pid.kc * pid.td}


def test_parallel_gains_round_trip():
    for g in (amigo(2.0, 1.5, 0.5, "PID"), ziegler_nichols(3.0, 2.0, "PI")):
        back = RuleGains.from_parallel("other", g.structure, g.gains)
        assert back.gains == pytest.approx(g.gains, rel=1e-12) and back.ti == pytest.approx(g.ti)


def test_rule_names_and_bad_input():
    assert set(RULES) == {"ziegler-nichols", "tyreus-luyben", "amigo"}
    assert ziegler_nichols(2.0, 1.0, "P").name == "ziegler-nichols-p"
    assert math.isinf(ziegler_nichols(2.0, 1.0, "P").ti)
    assert ziegler_nichols(2.0, 1.0, "P").to_dict()["ti"] is None
    with pytest.raises(ValueError, match="tyreus-luyben has PI, PID"):
        tyreus_luyben(1.0, 1.0, "P")
    with pytest.raises(ValueError, match="delay: must be > 0"):
        amigo(1.0, 1.0, 0.0)
    with pytest.raises(TypeError, match="ku: must be a number"):
        ziegler_nichols("4", 1.0)
