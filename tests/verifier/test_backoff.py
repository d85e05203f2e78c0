"""verifier/backoff.py: the pauses after failures in a row double up to the cap; a success starts over."""

from verifier.backoff import Backoff


def tries(b: Backoff, asks: int, fail: bool = True) -> list[int]:
    """Which of ``asks`` asks try (each try failing when ``fail``)."""
    out = []
    for k in range(asks):
        if b.ready():
            out.append(k)
            b.failed() if fail else b.succeeded()
    return out


def test_pauses_double_up_to_the_cap():
    # pauses 2, 4, 8, then 8 again (first 2, at most two doublings)
    assert tries(Backoff(2, 2), 40) == [0, 3, 8, 17, 26, 35]


def test_success_starts_over():
    b = Backoff(10, 3)
    assert tries(b, 12) == [0, 11]                 # pause 10, then a try fails again: pause 20
    b.succeeded()
    assert b.ready()
    b.failed()
    assert sum(b.ready() for _ in range(10)) == 0 and b.ready()   # the pause is 10 again, not 40


def test_zero_first_always_tries():
    assert tries(Backoff(0, 3), 5) == [0, 1, 2, 3, 4]
