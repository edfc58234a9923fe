"""Fast CSV text for numeric tables: every cell of a column formatted at once with numpy, no per-row Python.

Numbers print as DAIDALUS's FmPrecision(6) does: six decimals with trailing zeros dropped (one kept),
``infty``/``-infty`` for infinities; NaN prints as an empty cell. A row is the concatenation of its cells'
kept bytes, so the table is built as one byte matrix and one boolean mask.
"""

from __future__ import annotations

import numpy as np

Cell = tuple[np.ndarray, np.ndarray]  # (N, W) uint8 characters, (N, W) bool keep-mask

_ZERO = ord("0")


def _digits(values: np.ndarray, width: int) -> np.ndarray:
    powers = 10 ** np.arange(width - 1, -1, -1, dtype=np.int64)
    return ((values[:, None] // powers[None, :]) % 10).astype(np.uint8) + _ZERO


def _count_digits(values: np.ndarray, width: int) -> np.ndarray:
    n = np.ones(len(values), dtype=np.int64)
    for k in range(1, width):
        n += values >= 10 ** k
    return n


def integers(x: np.ndarray) -> Cell:
    x = np.asarray(x, dtype=np.int64)
    neg = x < 0
    a = np.abs(x)
    width = max(1, len(str(int(a.max())))) if len(a) else 1
    digits = _digits(a, width)
    ndig = _count_digits(a, width)
    keep = np.arange(width)[None, :] >= (width - ndig)[:, None]
    sign = np.full((len(x), 1), ord("-"), dtype=np.uint8)
    return np.hstack([sign, digits]), np.hstack([neg[:, None], keep])


# Digits and trailing zeros of 0…999: a few kilobytes that stay in cache, so a six-digit group is two gathers
# (a million-entry table would be as fast to index but miss the cache on every row). Each entry's three digit
# characters are packed in one uint32, because numpy gathers a 1-D word array several times faster than rows
# of a 2-D byte table.
_D3 = ((np.arange(1000)[:, None] // np.array([100, 10, 1])[None, :]) % 10).astype(np.uint8) + _ZERO
_P3 = np.zeros((1000, 4), np.uint8)
_P3[:, :3] = _D3
_P3 = _P3.view(np.uint32).ravel()
_TZ3 = np.array([3 if v == 0 else len(f"{v:03d}") - len(f"{v:03d}".rstrip("0")) for v in range(1000)], np.int8)
_SIX = [0, 1, 2, 4, 5, 6]  # the digit bytes of two packed words


def _six_digits(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Zero-padded digits (N, 6) of 0 ≤ v < 10⁶, and how many trailing zeros they end with."""
    hi, lo = np.divmod(v, 1000)
    packed = np.empty((len(v), 2), np.uint32)
    packed[:, 0] = _P3[hi]
    packed[:, 1] = _P3[lo]
    digits = packed.view(np.uint8).reshape(len(v), 8)[:, _SIX]
    return digits, np.where(lo == 0, 3 + _TZ3[hi], _TZ3[lo])


def fixed6(x: np.ndarray) -> Cell:
    x = np.asarray(x, dtype=float)
    n = len(x)
    finite = np.isfinite(x)
    all_finite = bool(finite.all())
    xf = x if all_finite else np.where(finite, x, 0.0)
    m = np.rint(np.abs(xf) * 1e6).astype(np.int64)
    neg = (xf < 0) & (m != 0)
    ip, fp = np.divmod(m, 1_000_000)
    top = int(ip.max()) if n else 0
    width = max(1, len(str(top)))
    w = 1 + width + 1 + 6
    chars = np.empty((n, w), np.uint8)
    keep = np.empty((n, w), bool)
    chars[:, 0] = ord("-")
    keep[:, 0] = neg
    if width <= 6:
        chars[:, 1:1 + width] = _six_digits(ip)[0][:, 6 - width:]
    else:
        chars[:, 1:1 + width] = _digits(ip, width)
    keep[:, 1:1 + width] = np.arange(width)[None, :] >= (width - _count_digits(ip, width))[:, None]
    chars[:, 1 + width] = ord(".")
    keep[:, 1 + width] = True
    frac, trailing = _six_digits(fp)
    chars[:, 2 + width:] = frac
    keep[:, 2 + width:] = np.arange(6)[None, :] < np.maximum(1, 6 - trailing)[:, None]
    if not all_finite:
        chars, keep = _specials(x, chars, keep)
    return chars, keep


def _specials(x: np.ndarray, chars: np.ndarray, keep: np.ndarray) -> Cell:
    w = max(chars.shape[1], 6)
    if chars.shape[1] < w:
        pad = w - chars.shape[1]
        chars = np.hstack([chars, np.zeros((len(x), pad), np.uint8)])
        keep = np.hstack([keep, np.zeros((len(x), pad), bool)])
    for mask, text in ((x == np.inf, b"infty"), (x == -np.inf, b"-infty"), (np.isnan(x), b"")):
        if mask.any():
            row = np.zeros(w, np.uint8)
            row[:len(text)] = np.frombuffer(text, np.uint8)
            chars[mask] = row
            keep[mask] = np.arange(w) < len(text)
    return chars, keep


def strings(values) -> Cell:
    """UTF-8 text cells. A numpy str array of ASCII text is read straight from its UCS-4 code points."""
    if isinstance(values, np.ndarray) and values.dtype.kind == "U" and len(values) and values.dtype.itemsize:
        codes = np.ascontiguousarray(values).view(np.uint32).reshape(len(values), -1)
        if int(codes.max()) < 128:
            chars = codes.astype(np.uint8)
            return chars, chars != 0
    arr = np.asarray([str(v).encode() for v in values], dtype="S")
    width = max(arr.dtype.itemsize, 1)
    chars = np.frombuffer(arr.tobytes(), np.uint8).reshape(len(arr), width) if len(arr) else \
        np.zeros((0, width), np.uint8)
    return chars, chars != 0


def table(cells: list[Cell], sep: str = ", ") -> bytes:
    """Rows of ``cells`` joined by ``sep``, one line each: one byte matrix filled in place, then compacted."""
    if not cells or len(cells[0][0]) == 0:
        return b""
    n = len(cells[0][0])
    sep_b, nl = np.frombuffer(sep.encode(), np.uint8), np.frombuffer(b"\n", np.uint8)
    width = sum(c.shape[1] for c, _ in cells) + len(sep_b) * (len(cells) - 1) + 1
    chars = np.empty((n, width), np.uint8)
    keep = np.empty((n, width), bool)
    at = 0
    for i, (c, k) in enumerate(cells):
        if i:
            chars[:, at:at + len(sep_b)] = sep_b
            keep[:, at:at + len(sep_b)] = True
            at += len(sep_b)
        chars[:, at:at + c.shape[1]] = c
        keep[:, at:at + c.shape[1]] = k
        at += c.shape[1]
    chars[:, at:] = nl
    keep[:, at:] = True
    return chars[keep].tobytes()
