"""The receive thread the MAVLink link and the NatNet source hand over to their caller."""

from __future__ import annotations

import threading
import time

from coop_fc.adapters.receive_thread import ReceiveThread


def _named(name: str) -> int:
    return sum(t.name == name for t in threading.enumerate())


def test_one_thread_at_a_time_stopped_then_started_again():
    runs: list[str] = []

    def loop() -> None:
        runs.append(threading.current_thread().name)
        while not receiver.stopping:
            time.sleep(0.001)

    receiver = ReceiveThread("rx-under-test", loop)
    assert not receiver.running
    receiver.stop()  # none runs: nothing to do
    receiver.start()
    receiver.start()  # already running: no second thread
    # (compared as tuples: an assert on one property would narrow it, for the type check, for
    # the rest of the test)
    assert (receiver.running, _named("rx-under-test")) == (True, 1)
    receiver.stop()
    assert (receiver.running, _named("rx-under-test")) == (False, 0)
    receiver.start()  # a restart clears the stop
    assert (receiver.running, receiver.stopping) == (True, False)
    receiver.stop()
    assert runs == ["rx-under-test", "rx-under-test"] and _named("rx-under-test") == 0
