"""Mutation fuzzing of input files: mutators, mutant corpora and the outcome of one reader call.

Used by the fuzz tests (``tests/*/test_fuzz_*.py``: a few hundred mutants per corpus, fixed seeds) and by
``benchmarks/fuzz_inputs.py`` (more mutants, one table). Nothing here knows a file format beyond "bytes
made of lines and numbers": a corpus is a dict of seed files (name → bytes), read from ``../shared/data``
at run time (never copied into the repository), and every mutant is built from one seed by one to three
mutators chosen by a seeded :class:`random.Random`.

Mutators (each ``(data, rng) -> data``):

* ``bit_flips`` – 1 to 8 random bits flipped;
* ``garbage`` – a short run of random bytes written over the data;
* ``truncate`` – cut at a random offset (a partly written file);
* ``line_shuffle`` – a window of lines shuffled, or two lines swapped (reordered sentences/records);
* ``line_drop`` / ``line_dup`` – a few lines deleted / repeated;
* ``blank_lines`` – blank lines inserted (padding, in the body or at the end);
* ``absurd_numbers`` – numeric tokens replaced by absurd values (1e9, 2**63, NaN, inf, -0, …);
* ``digit_edit`` – digits changed in place, keeping the width (column formats stay aligned: a corrupted
  satellite count, a wrong year);
* ``repeat_token`` – one whitespace-separated token repeated up to 10,000 times (a ring of repeated
  vertices, a very long record).

:func:`run_case` runs one reader call and classifies it: ``ok`` (a result), ``skip`` (a result that
counted skips), ``error`` (the project's own :class:`~shadowmatch.core.errors.ShadowMatchError`), or a
failure: ``raw:<ExceptionType>`` (anything else: a raw traceback), ``slow`` (over the time limit) or a
kind the caller's check returns (e.g. ``km_off``: a fix moved by kilometres that claims metres).
"""

from __future__ import annotations

import contextlib
import random
import re
import signal
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "ABSURD",
    "MUTATORS",
    "CaseResult",
    "FuzzTally",
    "Hang",
    "Mutator",
    "check_fuzzer",
    "mutants",
    "mutate",
    "run_case",
    "time_limit",
]

Mutator = Callable[[bytes, random.Random], bytes]

ABSURD: tuple[bytes, ...] = (
    b"1e9", b"-1e9", b"2e6", b"1e308", b"-1e308", b"1e-320", b"9223372036854775808", b"18446744073709551616",
    b"-9223372036854775809", b"99999999999999999999999", b"nan", b"NaN", b"inf", b"-inf", b"-0", b"0", b"0.0",
    b"1e999", b"4294967296", b"65536", b"-1",
)
"""Replacement values of :func:`absurd_numbers`."""

_NUM = re.compile(rb"-?\d+(?:\.\d+)?(?:[eEdD][+-]?\d+)?")


def bit_flips(data: bytes, rng: random.Random) -> bytes:
    if not data:
        return data
    b = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def garbage(data: bytes, rng: random.Random) -> bytes:
    if not data:
        return data
    n = rng.randint(1, 64)
    i = rng.randrange(len(data))
    return data[:i] + bytes(rng.randrange(256) for _ in range(n)) + data[i + n :]


def truncate(data: bytes, rng: random.Random) -> bytes:
    return data[: rng.randrange(len(data) + 1)] if data else data


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True)


def line_shuffle(data: bytes, rng: random.Random) -> bytes:
    ls = _lines(data)
    if len(ls) < 2:
        return data
    if rng.random() < 0.5:
        i, j = rng.randrange(len(ls)), rng.randrange(len(ls))
        ls[i], ls[j] = ls[j], ls[i]
    else:
        w = rng.randint(2, min(40, len(ls)))
        i = rng.randrange(len(ls) - w + 1)
        win = ls[i : i + w]
        rng.shuffle(win)
        ls[i : i + w] = win
    return b"".join(ls)


def line_drop(data: bytes, rng: random.Random) -> bytes:
    ls = _lines(data)
    for _ in range(rng.randint(1, 5)):
        if ls:
            del ls[rng.randrange(len(ls))]
    return b"".join(ls)


def line_dup(data: bytes, rng: random.Random) -> bytes:
    ls = _lines(data)
    if not ls:
        return data
    for _ in range(rng.randint(1, 5)):
        i = rng.randrange(len(ls))
        ls.insert(i, ls[i])
    return b"".join(ls)


def blank_lines(data: bytes, rng: random.Random) -> bytes:
    ls = _lines(data)
    nl = b"\r\n" if b"\r\n" in data[:4096] else b"\n"
    if rng.random() < 0.4 or not ls:
        if ls and not ls[-1].endswith(b"\n"):
            ls[-1] += nl
        return b"".join(ls) + nl * rng.randint(1, 50)  # padded at the end
    for _ in range(rng.randint(1, 10)):
        ls.insert(rng.randrange(len(ls) + 1), nl)
    return b"".join(ls)


def absurd_numbers(data: bytes, rng: random.Random) -> bytes:
    nums = list(_NUM.finditer(data[:2_000_000]))
    if not nums:
        return data
    out = bytearray(data)
    for m in sorted(rng.sample(nums, min(len(nums), rng.randint(1, 5))), key=lambda m: -m.start()):
        out[m.start() : m.end()] = rng.choice(ABSURD)
    return bytes(out)


def digit_edit(data: bytes, rng: random.Random) -> bytes:
    digits = [i for i, c in enumerate(data[:2_000_000]) if 48 <= c <= 57]
    if not digits:
        return data
    b = bytearray(data)
    for i in rng.sample(digits, min(len(digits), rng.randint(1, 4))):
        b[i] = 48 + rng.randrange(10)
    return bytes(b)


_TOKEN = re.compile(rb"[^\s<>\"',\[\]{}]+(?:,[^\s<>\"',\[\]{}]+)*")


def repeat_token(data: bytes, rng: random.Random) -> bytes:
    """A run of 1 to 8 tokens (coordinate tuples, numbers, vertex indices) repeated up to 10,000 times: a
    ring that traces itself again and again, a vertex list of absurd length."""
    toks = list(_TOKEN.finditer(data[:2_000_000]))
    if not toks:
        return data
    i = rng.randrange(len(toks))
    run = toks[i : i + rng.randint(1, 8)]
    n = rng.choice((10, 100, 1000, 10_000))
    start, end = run[0].start(), run[-1].end()
    span = data[start:end]
    sep = data[end : end + 1] if end < len(data) and data[end : end + 1] in (b" ", b",", b"\n") else b" "
    return data[:end] + (sep + span) * n + data[end:]


MUTATORS: dict[str, Mutator] = {
    "bit_flips": bit_flips,
    "garbage": garbage,
    "truncate": truncate,
    "line_shuffle": line_shuffle,
    "line_drop": line_drop,
    "line_dup": line_dup,
    "blank_lines": blank_lines,
    "absurd_numbers": absurd_numbers,
    "digit_edit": digit_edit,
    "repeat_token": repeat_token,
}
"""Every mutator by name."""


def mutate(data: bytes, rng: random.Random, names: tuple[str, ...] | None = None,
           max_ops: int = 3) -> tuple[bytes, list[str]]:
    """``data`` changed by 1 to ``max_ops`` mutators drawn from ``names`` (default: all; a name given twice
    is drawn twice as often); returns the mutant and the mutators applied, in order."""
    pool = list(names or MUTATORS)
    ops = [rng.choice(pool) for _ in range(rng.randint(1, max_ops))]
    for op in ops:
        data = MUTATORS[op](data, rng)
    return data, ops


def mutants(seeds: dict[str, bytes], n: int, seed: int, names: tuple[str, ...] | None = None,
            max_ops: int = 3) -> Iterator[tuple[str, bytes, list[str]]]:
    """``n`` mutants (seed file name, bytes, mutators) of the seed files, round robin, from ``seed``."""
    rng = random.Random(seed)
    keys = sorted(seeds)
    for i in range(n):
        k = keys[i % len(keys)]
        data, ops = mutate(seeds[k], rng, names, max_ops)
        yield k, data, ops


@dataclass
class CaseResult:
    """The outcome of one reader call: ``kind`` ('ok', 'skip', 'error' or a failure kind), the value it
    returned (or None), a one-line detail and the wall time [s]."""

    kind: str
    value: Any
    detail: str
    seconds: float

    @property
    def failed(self) -> bool:
        return self.kind not in ("ok", "skip", "error")


class Hang(BaseException):
    """Raised by :func:`time_limit` (a BaseException so that readers cannot swallow it)."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`Hang` in the block after ``seconds``, so that a Python-level hang shows as a failure
    (main thread only; elsewhere: no limit but the measure)."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return

    def on_alarm(signum: int, frame: Any) -> None:
        raise Hang(f"still running after {seconds:g} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_case(fn: Callable[[], Any], *, limit_s: float = 5.0, abort_s: float = 30.0,
             skipped: Callable[[Any], bool] | None = None,
             check: Callable[[Any], str | None] | None = None) -> CaseResult:
    """Call ``fn()`` and classify the outcome.

    ``skipped(value)``: whether a result counted skips (→ 'skip'); ``check(value)``: a failure kind for a
    result that is wrong (e.g. 'km_off'), or None. An exception of the project's tree is 'error'; any other
    is 'raw:<type>'; a call over ``limit_s`` is 'slow' (it is interrupted at ``abort_s``).
    """
    from shadowmatch.core.errors import ShadowMatchError

    t0 = time.perf_counter()
    try:
        with time_limit(abort_s):
            value = fn()
    except Hang:
        return CaseResult("slow", None, f"interrupted after {abort_s:.0f} s", time.perf_counter() - t0)
    except ShadowMatchError as exc:
        dt = time.perf_counter() - t0
        return CaseResult("slow" if dt > limit_s else "error", None, str(exc)[:200], dt)
    except Exception as exc:
        tb = traceback.extract_tb(exc.__traceback__)
        where = f"{tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else "?"
        return CaseResult(f"raw:{type(exc).__name__}", None, f"{where}: {exc}"[:300], time.perf_counter() - t0)
    dt = time.perf_counter() - t0
    if dt > limit_s:
        return CaseResult("slow", value, f"{dt:.1f} s", dt)
    bad = check(value) if check is not None else None
    if bad:
        return CaseResult(bad, value, bad, dt)
    return CaseResult("skip" if skipped is not None and skipped(value) else "ok", value, "", dt)


@dataclass
class FuzzTally:
    """What one fuzzer did: inputs tried, outcomes by kind, the first example of each failure, time."""

    name: str
    tried: int = 0
    kinds: Counter[str] = field(default_factory=Counter)
    examples: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0
    slowest_s: float = 0.0

    def add(self, r: CaseResult, label: str = "") -> None:
        self.tried += 1
        self.kinds[r.kind] += 1
        self.seconds += r.seconds
        self.slowest_s = max(self.slowest_s, r.seconds)
        if r.failed:
            self.examples.setdefault(r.kind, f"{label}: {r.detail}")

    @property
    def failures(self) -> dict[str, int]:
        """Failure counts by kind (raw exceptions, slow calls, wrong results): all zero when it passes."""
        return {k: v for k, v in sorted(self.kinds.items()) if k not in ("ok", "skip", "error")}

    def summary(self) -> str:
        ok = ", ".join(f"{k} {self.kinds[k]}" for k in ("ok", "skip", "error") if self.kinds[k])
        bad = ", ".join(f"{k} {v}" for k, v in self.failures.items()) or "none"
        ex = "".join(f"\n    {k}: {v}" for k, v in self.examples.items())
        return f"{self.name}: {self.tried} inputs ({ok}); failures: {bad}; {self.seconds:.1f} s{ex}"


def check_fuzzer(name: str, fuzz: Callable[..., FuzzTally], corpus: Callable[[], Any], n: int,
                 reached: tuple[str, ...] = ("ok", "skip")) -> FuzzTally:
    """Run one fuzzer of ``n`` mutants in a test: skip when its ``corpus`` is absent (no shared data), else
    assert no failure of any kind and that some mutants reached the reader (outcomes ``reached``)."""
    import pytest

    if not corpus():
        pytest.skip(f"no {name} files in the shared data")
    tally = fuzz(n=n)
    assert tally.tried == n
    assert tally.failures == {}, tally.summary()
    assert sum(tally.kinds[k] for k in reached) > 0, tally.summary()
    return tally
