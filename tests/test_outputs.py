"""auvmj.outputs' signal handling: a signal raised where its exception cannot propagate is not lost."""

from __future__ import annotations

import os
import signal

import pytest

from auvmj import outputs
from auvmj.errors import Interrupted


class _SignalsItselfWhenCollected:
    def __del__(self):  # Python prints "Exception ignored in ..." for what a finaliser raises
        os.kill(os.getpid(), signal.SIGTERM)
        total = 0
        for i in range(10000):  # the handler runs between these bytecodes, inside the finaliser
            total += i


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the swallowed one, on purpose
def test_a_signal_whose_exception_a_finaliser_swallowed_is_raised_again_by_the_wait_loops_check():
    with outputs.signals_unwind():
        obj = _SignalsItselfWhenCollected()
        del obj  # the handler's Interrupted is swallowed here: without the check the caller never sees it
        with pytest.raises(Interrupted, match="SIGTERM"):
            outputs.raise_lost_signal()
        outputs.raise_lost_signal()  # raised once: a second check has nothing to raise
        obj = _SignalsItselfWhenCollected()
        del obj
    with outputs.signals_unwind():  # one left by an earlier block is not raised in the next
        outputs.raise_lost_signal()
