"""`vista_edge.stop`: deferred and raising modes, the second signal inside `abandonable()`."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator

import pytest

from vista_edge.stop import Abandoned, Stopped, StopSignals


@pytest.fixture
def signals() -> Iterator[StopSignals]:
    installed = StopSignals().install()
    yield installed
    installed.uninstall()


def _send(number: signal.Signals) -> None:
    os.kill(os.getpid(), number)  # the handler runs before os.kill returns to Python code


def test_deferred_signals_are_only_recorded(signals: StopSignals) -> None:
    _send(signal.SIGTERM)
    _send(signal.SIGINT)
    assert signals.received == ["SIGTERM", "SIGINT"] and signals.first == "SIGTERM"
    assert signals.exit_code == 0  # the first signal decides: SIGTERM asks for a clean stop


def test_sigint_first_exits_130(signals: StopSignals) -> None:
    _send(signal.SIGINT)
    assert signals.exit_code == 130


def test_raising_mode_raises_and_an_earlier_signal_raises_on_entry(signals: StopSignals) -> None:
    with pytest.raises(Stopped) as raised, signals.raising():
        _send(signal.SIGHUP)
    assert raised.value.name == "SIGHUP" and raised.value.exit_code == 128 + signal.SIGHUP
    with pytest.raises(Stopped), signals.raising():
        pass


def test_only_a_second_signal_abandons(signals: StopSignals) -> None:
    with signals.abandonable():
        _send(signal.SIGINT)  # the first stop: keep optimising
    assert signals.received == ["SIGINT"]
    with pytest.raises(Abandoned), signals.abandonable():
        _send(signal.SIGTERM)
    with pytest.raises(Abandoned), signals.abandonable():  # two already came: abandon at once
        pass


def test_uninstall_gives_the_handlers_back() -> None:
    before = signal.getsignal(signal.SIGTERM)
    StopSignals().install().uninstall()
    assert signal.getsignal(signal.SIGTERM) is before
