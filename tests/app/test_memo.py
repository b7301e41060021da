"""Memo: one make() per key at a time, shared by every thread that asks meanwhile."""
from __future__ import annotations

import threading
import time

import pytest

from drivefail_app.memo import Later, Memo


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


def _until_idle(later: Later, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not later.idle():
        assert time.monotonic() < deadline, "the background never finished"
        time.sleep(0.01)


def test_later_makes_a_value_once_in_the_background():
    later, memo, calls = Later(), Memo(4), []
    release = threading.Event()

    def make():
        calls.append(threading.current_thread().name)
        release.wait(10)
        return "value"

    assert later(memo, "k", make) is None and not later.idle()
    assert later(memo, "k", make) is None  # asked again while it is made: not queued twice
    release.set()
    _until_idle(later)
    assert later(memo, "k", lambda: pytest.fail("made again")) == "value"
    assert memo.peek("k") == "value"
    assert len(calls) == 1 and calls[0].startswith("drivefail-later")


def test_later_makes_only_the_newest_requests_waiting():
    """A slider dragged over many thresholds: of the requests not started, the `keep` newest
    are made, newest first; the older ones never."""
    later, memo, made = Later(keep=2), Memo(8), []
    busy, release = threading.Event(), threading.Event()

    def blocking():
        busy.set()
        release.wait(10)
        made.append("running")
        return "running"

    later(memo, "running", blocking)
    busy.wait(10)  # the worker is taken: the next ones queue
    for key in ("a", "b", "c", "d"):
        later(memo, key, lambda key=key: made.append(key) or key)
    later(memo, "c", lambda: made.append("c twice") or "c")  # asked again: newest, not twice
    release.set()
    _until_idle(later)
    assert made == ["running", "c", "d"]  # c was asked last
    assert memo.peek("a") is None and memo.peek("b") is None
    assert later(memo, "a", lambda: "a") is None  # a dropped key is queued again when asked
    _until_idle(later)
    assert memo.peek("a") == "a"


def test_later_gives_a_failure_to_the_next_caller():
    later, memo = Later(), Memo(4)

    def failing():
        raise ValueError("bad column")

    assert later(memo, "k", failing) is None
    _until_idle(later)
    with pytest.raises(ValueError, match="bad column"):
        later(memo, "k", failing)
    assert later(memo, "k", lambda: "fixed") is None  # asked again: queued again
    _until_idle(later)
    assert memo.peek("k") == "fixed"


def test_later_starts_once_no_page_is_drawn_or_after_the_longest_wait():
    """The background yields Python's lock to the pages: a value asked during a page's script
    starts when every page script is done, or after ``max_wait_s`` if pages keep running."""
    from drivefail_app.memo import Drawing

    drawing = Drawing(max_wait_s=30)
    later, memo, started = Later(drawing=drawing), Memo(4), []
    with drawing, drawing:  # two sessions' pages
        later(memo, "k", lambda: started.append(time.monotonic()) or "v")
        time.sleep(0.3)
        assert started == []  # still drawing: not started
    done = time.monotonic()
    _until_idle(later)
    assert memo.peek("k") == "v" and started[0] >= done

    impatient = Drawing(max_wait_s=0.2)
    later = Later(drawing=impatient)
    with impatient:  # a page that never ends does not hold the background for ever
        t0 = time.monotonic()
        later(memo, "j", lambda: "w")
        _until_idle(later)
        assert memo.peek("j") == "w" and time.monotonic() - t0 >= 0.2
