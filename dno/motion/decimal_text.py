"""Fast parse of whitespace-separated decimal numbers that all carry the same number of decimals.

Motion rows written by DCC tools (and by this project) are `%.Nf` numbers: `-12.345678`. numpy's
float text parse reads them at a few tens of MB/s (a 10-minute 120 fps take's 120 MB took 17 s);
its integer parse is about five times faster. So the dots are removed, the text is read as
integers m, and each value is m / 10**N: m and 10**N are exact doubles (|m| < 2**53, N <= 15), so
the division is correctly rounded, the same double as a correctly rounded float parse of the
token. Any text this does not cover (exponents, nan, mixed decimal counts, a malformed token)
gives None and the caller parses it the general way (which also says what is wrong, and where).
"""

from __future__ import annotations

import warnings

import numpy as np

_CHUNK_CHARS = 1 << 24  # text parsed per pass: the dot-free copy and the integers stay small
_MAX_DECIMALS = 15
_EXACT = 2.0 ** 53  # integers below this are exact doubles


def parse_fixed_decimals(text: str) -> np.ndarray | None:
    """The numbers of `text` (whitespace separated) as a flat float64 array, or None when not every
    token is a plain decimal with the same number of digits after its dot (use a general parse then)."""
    parts, at = [], 0
    while at < len(text):
        end = text.find("\n", at + _CHUNK_CHARS)
        end = len(text) if end < 0 else end + 1
        values = _parse_chunk(text[at:end])
        if values is None:
            return None
        parts.append(values)
        at = end
    return np.concatenate(parts) if parts else None


def _decimals_of(raw: np.ndarray, dots: np.ndarray) -> int | None:
    """The digits after every dot (raw: the text's bytes, blank-padded, dots: the dots' positions)
    when each dot is followed by that many non-blank bytes and then a blank, else None."""
    blank = np.flatnonzero(raw[dots[0] + 1: dots[0] + _MAX_DECIMALS + 2] <= 32)
    if not len(blank):
        return None
    decimals = int(blank[0])
    for k in range(1, decimals + 1):  # one pass per digit place: cheaper than a (dots, decimals) gather
        if (raw[dots + k] <= 32).any():
            return None
    return decimals if (raw[dots + decimals + 1] <= 32).all() else None


def _parse_chunk(text: str) -> np.ndarray | None:
    try:
        raw = np.frombuffer((text + " " * (_MAX_DECIMALS + 2)).encode("ascii"), np.uint8)
    except UnicodeEncodeError:
        return None
    dots = np.flatnonzero(raw == ord("."))
    if not len(dots):
        return None
    decimals = _decimals_of(raw, dots)
    if decimals is None:
        return None
    try:
        with warnings.catch_warnings():  # numpy warns (DeprecationWarning) where a token is not an integer
            warnings.simplefilter("error", DeprecationWarning)
            mantissas = np.fromstring(text.replace(".", ""), dtype=np.int64, sep=" ")
    except (DeprecationWarning, ValueError):
        return None
    # each dot ends its token's integer part and no token holds two (each is `decimals` bytes before its
    # token's end), so as many integers as dots means one dot per token
    if len(mantissas) != len(dots) or not np.abs(mantissas).max() < _EXACT:
        return None
    values = mantissas / 10.0 ** decimals
    _signed_zeros(raw, dots, values)
    return values


def _signed_zeros(raw: np.ndarray, dots: np.ndarray, values: np.ndarray) -> None:
    """Give `-0.000` tokens the sign a float parse gives them (-0.0), in place (dots: each token's dot)."""
    zeros = np.flatnonzero(values == 0)
    before = dots[zeros] - 1  # walk left over the zeros of the integer part to the sign, if any
    for _ in range(_MAX_DECIMALS + 2):
        more = raw[before] == ord("0")
        if not more.any():
            break
        before[more] -= 1
    values[zeros[raw[before] == ord("-")]] = -0.0
