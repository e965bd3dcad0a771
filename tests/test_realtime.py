"""The real-time loop on a clock: the send instants, the fallback on a missed deadline, the late
result handed back, the stop after consecutive misses, the statistics (no timing assertions: the
assertions are about which command went out when, in steps)."""
import threading
import time

import pytest

from thrust_nmpc.errors import ParameterError
from thrust_nmpc.realtime.clock import Clock, ScaledClock
from thrust_nmpc.realtime.loop import RealTimeLoop, StopLoop


def _run(loop, steps, slow=(), fallback_value="F", stop_at=None):
    sent, late = [], []

    def measure(k, t):
        if stop_at is not None and k == stop_at:
            raise StopLoop("the plant says stop")
        return k, 0.001

    def compute(k, m):
        if k in slow:
            time.sleep(2.5 * loop.period / loop.clock.scale)
        return f"u{k}"

    stats, reason = loop.run(steps, measure, compute, lambda k, u: sent.append((k, u)),
                             lambda k, why: fallback_value, late=lambda k, u: late.append((k, u)))
    return stats, reason, sent, late


def test_next_period_sends_each_command_one_period_later():
    loop = RealTimeLoop(ScaledClock(2.0), 0.05)
    stats, reason, sent, _ = _run(loop, 5)
    assert reason is None and sent == [(k, f"u{k}") for k in range(5)]
    for s in stats.steps:                 # step k's command is scheduled at t_{k+1}
        assert s.send_scheduled == pytest.approx(s.scheduled + 0.05)
    assert stats.misses == 0 and stats.summary()["steps"] == 5


def test_overrun_sends_the_fallback_and_hands_back_the_late_result():
    loop = RealTimeLoop(ScaledClock(2.0), 0.05, max_consecutive_misses=5)
    stats, reason, sent, late = _run(loop, 6, slow={1})
    assert reason is None
    assert sent[1] == (1, "F") and sent[0] == (0, "u0") and sent[-1] == (5, "u5")
    assert (1, "u1") in late                                  # the late solve's output, for reconciliation
    assert [s.why for s in stats.steps][1:3] == ["overrun", "busy"]
    assert stats.misses >= 2


def test_consecutive_misses_stop_the_loop_and_a_missing_fallback_too():
    loop = RealTimeLoop(ScaledClock(2.0), 0.05, max_consecutive_misses=2)
    _, reason, _, _ = _run(loop, 6, slow={0})
    assert "2 deadline misses in a row" in reason
    loop = RealTimeLoop(ScaledClock(2.0), 0.05)
    _, reason, _, _ = _run(loop, 4, slow={0}, fallback_value=None)
    assert "no fallback command" in reason


def test_asap_sends_when_ready_and_stop_requests():
    loop = RealTimeLoop(ScaledClock(2.0), 0.05, send_at="asap")
    stats, reason, sent, _ = _run(loop, 3)
    assert sent == [(0, "u0"), (1, "u1"), (2, "u2")]
    _, reason, sent, _ = _run(RealTimeLoop(ScaledClock(2.0), 0.05), 5, stop_at=2)
    assert reason == "the plant says stop" and [k for k, _ in sent] == [0, 1]
    ev = threading.Event()
    ev.set()
    _, reason, _, _ = _run(RealTimeLoop(Clock(), 0.05, stop=ev), 3)
    assert reason == "stopped"


def test_loop_arguments_are_checked():
    with pytest.raises(ParameterError, match="send_at"):
        RealTimeLoop(Clock(), 0.1, send_at="later")
    with pytest.raises(ParameterError, match="period"):
        RealTimeLoop(Clock(), 0.0)
    with pytest.raises(ParameterError, match="clock scale"):
        ScaledClock(0.0)
