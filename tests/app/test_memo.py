"""Memo: one make() per key at a time, shared by every thread that asks meanwhile."""
from __future__ import annotations

import threading

import pytest

from drivefail_app.memo import Memo


def _second_caller(memo, key, make):
    """memo(key, make) in a thread; ([result or exception], thread)."""
    out = []

    def run():
        try:
            out.append(memo(key, make))
        except Exception as e:  # noqa: BLE001 - handed to the test
            out.append(e)
    t = threading.Thread(target=run)
    t.start()
    return out, t


def test_a_key_being_made_is_waited_for_not_made_again():
    memo, started, release = Memo(4), threading.Event(), threading.Event()
    calls = []

    def slow():
        calls.append("first")
        started.set()
        release.wait(10)
        return object()

    first, t1 = _second_caller(memo, "k", slow)
    started.wait(10)
    second, t2 = _second_caller(memo, "k", lambda: calls.append("second") or object())
    t2.join(0.3)  # the second caller is waiting (the old memo made its own value by now)
    release.set()
    t1.join(10), t2.join(10)
    assert calls == ["first"]
    assert second[0] is first[0] and memo.peek("k") is first[0]


def test_when_the_maker_fails_a_waiter_makes_it():
    memo, started, release = Memo(4), threading.Event(), threading.Event()

    def failing():
        started.set()
        release.wait(10)
        raise ValueError("no")

    first, t1 = _second_caller(memo, "k", failing)
    started.wait(10)
    second, t2 = _second_caller(memo, "k", lambda: "made again")
    t2.join(0.3)
    release.set()
    t1.join(10), t2.join(10)
    assert isinstance(first[0], ValueError) and second == ["made again"]
    assert memo("k", lambda: pytest.fail("kept")) == "made again"


def test_make_asking_for_its_own_key_does_not_wait_on_itself():
    memo = Memo(4)
    assert memo("k", lambda: memo("k", lambda: 1) + 1) == 2
    assert memo.peek("k") == 2
