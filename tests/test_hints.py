"""Choosing the kernels' code-generation hints per CPU (tuner._hints, tuner._warmup):
the override, the record, the choice, and that no hint changes a number."""

import json

import numpy as np
import pytest

import tuner.simulator as sim
from tuner import _hints
from tuner.metrics import ACC
from tuner._llvm_hints import ALL_HINTS, INLINE_STEPS, MASKED_STORES, NO_HINTS, WIDE_VECTORS
from tuner._warmup import MARGIN, choose
from tuner.settings import make_settings


@pytest.fixture
def fresh_choice(monkeypatch, tmp_path):
    """The choice read anew, with the record in ``tmp_path``; the process's own choice
    is restored afterwards."""
    record = tmp_path / _hints.RECORD
    monkeypatch.setattr(_hints, "record_path", lambda: record)
    monkeypatch.delenv(_hints.ENV, raising=False)
    _hints._choice.cache_clear()
    yield record
    _hints._choice.cache_clear()


def _write(record, entries):
    record.write_text(json.dumps({"entries": entries}))


def test_no_record_means_the_default(fresh_choice):
    assert _hints.DEFAULT == INLINE_STEPS
    assert all(_hints.chosen(family) == _hints.DEFAULT for family in _hints.FAMILIES)


def test_the_record_of_this_cpu_decides(fresh_choice):
    here = _hints.cpu_identity()
    other = {**here, "cpu": "another-cpu"}
    _write(fresh_choice, [
        {"identity": other, "hints": {"paper": ["masked"], "general": ["masked"]}},
        {"identity": here, "hints": {"paper": ["inline", "masked"], "general": []}},
    ])
    assert _hints.chosen("paper") == INLINE_STEPS | MASKED_STORES
    assert _hints.chosen("general") == NO_HINTS


def test_another_cpu_or_llvm_record_is_not_used(fresh_choice):
    here = _hints.cpu_identity()
    _write(fresh_choice, [{"identity": {**here, "llvmlite": "0.0.1"},
                           "hints": {"paper": ["masked"], "general": ["masked"]}}])
    assert _hints.chosen("paper") == _hints.DEFAULT


@pytest.mark.parametrize("text", ["not json", '{"entries": 3}', '{"entries": [{"identity": 1}]}',
                                  "[]"])
def test_an_unreadable_record_counts_as_none(fresh_choice, text):
    fresh_choice.write_text(text)
    assert _hints.chosen("paper") == _hints.DEFAULT


def test_a_damaged_entry_of_this_cpu_counts_as_none(fresh_choice):
    _write(fresh_choice, [{"identity": _hints.cpu_identity(), "hints": {"paper": ["turbo"]}}])
    assert _hints.chosen("paper") == _hints.DEFAULT


def test_the_environment_overrides_the_record(fresh_choice, monkeypatch):
    _write(fresh_choice, [{"identity": _hints.cpu_identity(),
                           "hints": {"paper": ["inline"], "general": ["inline"]}}])
    monkeypatch.setenv(_hints.ENV, "masked, wide")
    assert _hints.chosen("general") == MASKED_STORES | WIDE_VECTORS
    _hints._choice.cache_clear()
    monkeypatch.setenv(_hints.ENV, "none")
    assert _hints.chosen("paper") == NO_HINTS
    _hints._choice.cache_clear()
    monkeypatch.setenv(_hints.ENV, "inline,turbo")
    with pytest.raises(ValueError, match="TUNER_KERNEL_HINTS: unknown kernel hint 'turbo'"):
        _hints.chosen("paper")


def test_recording_replaces_only_this_cpus_entry():
    here = _hints.cpu_identity()
    other = {**here, "cpu": "another-cpu"}
    old = [{"identity": other, "hints": {"paper": []}}, {"identity": here, "hints": {}}]
    new = _hints.record_entry(old, here, {"paper": ["inline"]}, {"paper": {"none": 1.0}})
    assert new["entries"] == [old[0], {"identity": here, "hints": {"paper": ["inline"]},
                                       "seconds": {"paper": {"none": 1.0}}}]


def _timer(cost):
    """A stand-in for a kernel's run time: ``cost[hints]`` seconds."""
    return lambda hints: cost[hints]


def test_a_hint_is_kept_only_where_it_earns_its_place():
    slower = 1.0 - MARGIN / 2  # faster, but by less than the margin
    cost = {NO_HINTS: 1.0, INLINE_STEPS: 0.8, MASKED_STORES: 1.2,
            INLINE_STEPS | MASKED_STORES: 0.9, INLINE_STEPS | WIDE_VECTORS: 0.8 * slower}
    bits = [INLINE_STEPS, WIDE_VECTORS, MASKED_STORES]
    kept, timings = choose(_timer(cost), bits, NO_HINTS, repeat=2)
    assert kept == INLINE_STEPS
    assert timings == [{"none": 1.0, "inline": 0.8}, {"inline": 0.8, "wide,inline": 0.8 * slower},
                       {"inline": 0.8, "inline,masked": 0.9}]
    # from a start that has a hint, the hint goes if the kernel is faster without it
    cost = {INLINE_STEPS: 1.0, NO_HINTS: 0.9, MASKED_STORES: 0.7}
    assert choose(_timer(cost), [INLINE_STEPS, MASKED_STORES], INLINE_STEPS)[0] == MASKED_STORES


def _acc(hints, **overrides):
    rng = np.random.default_rng(3)
    kp, ki, kd = rng.uniform(0, 30, 300), rng.uniform(0, 40, 300), rng.uniform(0, 6, 300)
    kd[:20] = 1e250  # runs that overflow to inf and NaN
    return sim._run(kp, ki, kd, make_settings(**overrides), False, hints=hints)[4]


@pytest.mark.parametrize("overrides", [{}, {"w_max": 15.0}], ids=["paper", "saturation"])
def test_no_hint_changes_a_number(overrides):
    """Every metric (rise, all sums) of the paper-mode and of a general kernel, with
    no hints and with all of them: the same bits, diverged runs included."""
    plain, hinted = _acc(NO_HINTS, **overrides), _acc(ALL_HINTS, **overrides)
    # overflowed runs (paper mode), saturated steps (saturation)
    assert (np.isnan(plain[:, ACC.index("x_final")]).any() or overrides) and (
        (plain[:, ACC.index("n_sat")] > 0).any() or not overrides)
    assert plain.tobytes() == hinted.tobytes()


def test_the_warm_up_records_what_it_chose_and_the_process_reads_it(fresh_choice, monkeypatch):
    """record() with stand-in timings: inlining pays in the paper-mode kernels and
    costs in the general ones, where masked stores pay."""
    import tuner.simulator
    from tuner._warmup import record

    def seconds(family, hints, kp, ki, kd):
        if family == "paper":
            return 0.5 if hints & INLINE_STEPS else 1.0
        return (0.5 if hints & MASKED_STORES else 1.0) * (1.2 if hints & INLINE_STEPS else 1.0)

    monkeypatch.setattr(tuner.simulator, "hint_seconds", seconds)
    entry = record()
    assert entry["identity"] == _hints.cpu_identity()
    assert entry["hints"] == {"paper": ["inline"], "general": ["masked"]}
    steps = entry["seconds"]["general"]
    assert set(steps[0]) == {"inline", "none"} and set(steps[-1]) == {"none", "masked"}
    assert _hints.read_record(fresh_choice) == [entry]
    assert (_hints.chosen("paper"), _hints.chosen("general")) == (INLINE_STEPS, MASKED_STORES)
