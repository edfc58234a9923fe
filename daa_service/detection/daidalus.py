"""DAIDALUS file formats: ``.daa`` encounter files and ``.conf`` configurations. Units convert to SI here.

``.daa``: a header line of column names, a units line, then one row per aircraft per time step; the first
aircraft of each time step is the ownship unless another is named. Both public layouts are read:
``NAME lat lon alt vx vy vz time`` and ``NAME lat lon alt trk gs vs [heading airspeed] time [alerter] [SUM]``
(plus the Euclidean ``sx sy sz`` forms). ``.conf``: ``key = value [unit]`` lines.
Errors name the file and line.
"""

from __future__ import annotations

import codecs
import io
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geo import G

UNITS = {  # to SI
    "m": 1.0, "meter": 1.0, "km": 1000.0, "ft": 0.3048, "nmi": 1852.0, "nm": 1852.0, "NM": 1852.0, "mi": 1609.344,
    "s": 1.0, "sec": 1.0, "min": 60.0, "h": 3600.0, "hr": 3600.0, "ms": 1e-3,
    "knot": 1852.0 / 3600.0, "kn": 1852.0 / 3600.0, "kts": 1852.0 / 3600.0, "m/s": 1.0, "fpm": 0.3048 / 60.0,
    "ft/min": 0.3048 / 60.0, "nmi/s": 1852.0, "ft/s": 0.3048, "km/h": 1000.0 / 3600.0, "mph": 1609.344 / 3600.0,
    "deg": 1.0, "rad": 180.0 / math.pi,  # angles are kept in degrees
    "m/s^2": 1.0, "G": G, "deg/s": 1.0,
    "none": 1.0, "unitless": 1.0, "unspecified": 1.0, "": 1.0,
}


class DaidalusFormatError(ValueError):
    """A .daa or .conf file we cannot read: the message names the file and line."""


def to_si(value: float, unit: str, where: str) -> float:
    try:
        return value * UNITS[unit]
    except KeyError:
        raise DaidalusFormatError(f"{where}: unknown unit [{unit}] (known: {', '.join(sorted(k for k in UNITS if k))})") from None


# -- .daa ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Encounter:
    """Every row of a .daa file, SI units, in file order."""

    path: str
    names: np.ndarray  # (R,) str
    time_s: np.ndarray
    lat_deg: np.ndarray  # NaN for Euclidean files
    lon_deg: np.ndarray
    x_m: np.ndarray  # Euclidean files only (east)
    y_m: np.ndarray  # (north)
    alt_m: np.ndarray
    v_east: np.ndarray
    v_north: np.ndarray
    v_up: np.ndarray
    alerter: np.ndarray  # (R,) int, 1 when the file has no alerter column
    std: dict[str, np.ndarray] = field(default_factory=dict)  # SUM columns, SI
    latlon: bool = True
    # Air velocity from heading/airspeed columns, when the file has them (wind = ground − air, per aircraft)
    air_east: np.ndarray | None = None
    air_north: np.ndarray | None = None

    def steps(self, ownship: str | None = None):
        """Yield (time, ownship row, traffic rows) for each time step (consecutive rows with one time)."""
        # Rows may come grouped by time or by aircraft: a time step is every row with that time, in file order.
        order = np.argsort(self.time_s, kind="stable")
        t = self.time_s[order]
        bounds = np.flatnonzero(np.diff(t) != 0) + 1
        for rows in np.split(order, bounds):
            if ownship is None:
                own = int(rows[0])
            else:
                hits = rows[self.names[rows] == ownship]
                if len(hits) == 0:
                    continue  # as DAIDALUS: no ownship, nothing at this step
                own = int(hits[0])
            traffic = rows[rows != own]
            if len(traffic) > 1:  # an aircraft listed twice in one time step: its last row counts, as in DAIDALUS
                names = self.names[traffic]
                _, last = np.unique(names[::-1], return_index=True)
                if len(last) < len(traffic):
                    traffic = np.sort(traffic[len(traffic) - 1 - last])
            yield float(self.time_s[own]), own, traffic


_SPLIT = re.compile(r"[,\s]+")


def _cells(line: str) -> list[str]:
    return [c for c in _SPLIT.split(line.strip()) if c]


def _parse_rows(p: Path, rows: list[tuple[int, str]], cols: list[str], name_col: int, need: list[str]):
    """Names and an (R, C) float array. A fast path parses all numbers in one numpy call; when a row is
    malformed, a slow pass finds it and names the line."""
    n, width = len(rows), len(cols)
    if n == 0:
        raise DaidalusFormatError(f"{p}: no data rows after the header and units lines")
    names = np.empty(n, dtype=object)
    if name_col == 0:
        # Comma-separated rows must each hold width−1 commas, so a short row and a long one cannot cancel out.
        commas_ok = "," in rows[0][1] and all(line.count(",") == width - 1 for _, line in rows)
        split = None
        if commas_ok:
            heads, _, tails = zip(*(line.partition(",") for _, line in rows))
            names[:] = [h.strip() for h in heads]
            body, sep = ",".join(tails), ","
        else:
            split = [_FIRST.split(line.strip(), 1) for _, line in rows]
            if all(len(parts) == 2 for parts in split):
                names[:] = [parts[0] for parts in split]
                body, sep = " ".join(parts[1] for parts in split), " "
            else:
                body, sep = "", " "
        if body:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)  # fromstring stops at a non-number
                try:
                    flat = np.fromstring(body, sep=sep)
                except ValueError:
                    flat = np.zeros(0)
            if flat.size == n * (width - 1):
                return names, np.hstack([np.full((n, 1), np.nan), flat.reshape(n, width - 1)])
            # a non-number or a missing value somewhere: the slow pass says where
    data = np.full((n, width), np.nan)
    for r, (lineno, line) in enumerate(rows):
        cells = _cells(line)
        if len(cells) != width:
            raise DaidalusFormatError(f"{p}:{lineno}: {len(cells)} values for {width} columns")
        names[r] = cells[name_col]
        for k, cell in enumerate(cells):
            if k == name_col:
                continue
            try:
                data[r, k] = float(cell)
            except ValueError:
                if cols[k] in need:
                    raise DaidalusFormatError(f"{p}:{lineno}: column {cols[k]}: {cell!r} is not a number") from None
    return names, data


_FIRST = re.compile(r"\s*,\s*|\s+")


def _header_lines(text: str, count: int = 2) -> tuple[list[tuple[int, str]], int]:
    """The first ``count`` lines that are not blank or comments (with their numbers), and the offset after them."""
    found, at, lineno = [], 0, 0
    while len(found) < count and at < len(text):
        end = text.find("\n", at)
        end = len(text) if end < 0 else end + 1
        lineno += 1
        ln = text[at:end]
        at = end
        if (s := ln.lstrip()) and s[0] != "#":
            found.append((lineno, ln.rstrip("\r\n")))
    return found, at


# Above this many rows pandas' C parser pays for its import (measured: 0.23 s to import; the numpy path parses
# 24 200 rows in 0.08 s to pandas' 0.04 s, so it wins only past ~150 000 rows)
_PANDAS_MIN_ROWS = 150_000


def _parse_body_pandas(body: str, width: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Names and the (R, C) float array by pandas' C parser (its floats are correctly rounded, as float()'s);
    None whenever the body is not a clean table of numbers, so the careful reader names the bad line."""
    try:
        import pandas as pd
    except ImportError:
        return None
    first = _header_lines(body, 1)[0]
    first = first[0][1] if first else ""
    try:
        df = pd.read_csv(io.StringIO(body), header=None, sep="," if "," in first else r"\s+", skipinitialspace=True,
                         comment="#" if "#" in body else None, dtype={0: str}, engine="c")
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError):
        return None
    if df.shape[1] != width:
        return None
    values = df.iloc[:, 1:]
    if not all(dt.kind in "fi" for dt in values.dtypes):
        return None
    data = np.empty((len(df), width))
    data[:, 0] = np.nan
    data[:, 1:] = values.to_numpy(dtype=float)
    if np.isnan(data[:, 1:]).any():  # a short row or an empty cell
        return None
    if df.iloc[:, 0].isna().any() or " ," in body or "\t," in body:  # a missing name, or spaces before a comma
        return None
    names = df.iloc[:, 0].to_numpy(dtype=object)
    return names, data


@dataclass(frozen=True, slots=True)
class _Layout:
    """A .daa file's columns as its header and units lines give them."""

    path: Path
    cols: list[str]
    units: list[str]
    index: dict[str, int]
    latlon: bool
    polar: bool
    need: list[str]
    units_line: int


def _layout(p: Path, text: str) -> tuple[_Layout, int]:
    """The layout from the header and units lines at the top of ``text``, and the offset after them."""
    lines, body_at = _header_lines(text)
    if len(lines) < 2:
        raise DaidalusFormatError(f"{p}: no header and units lines")
    (hline, header), (uline, units_line) = lines[0], lines[1]
    cols = [c.lower() for c in _cells(header)]
    units = [u.strip("[]") for u in _cells(units_line)]
    if len(units) != len(cols):
        raise DaidalusFormatError(f"{p}:{uline}: {len(units)} units for {len(cols)} columns")
    index = {c: k for k, c in enumerate(cols)}
    latlon = "lat" in index
    need = ["name", "time", "alt"] + (["lat", "lon"] if latlon else ["sx", "sy"])
    polar = "trk" in index or "gs" in index
    need += ["trk", "gs", "vs"] if polar else ["vx", "vy", "vz"]
    alias = {"sz": "alt"}
    for k, v in alias.items():
        if k in index and v not in index:
            index[v] = index[k]
    missing = [c for c in need if c not in index]
    if missing:
        raise DaidalusFormatError(f"{p}:{hline}: missing column(s) {', '.join(missing)} "
                                  f"(columns: {', '.join(cols)})")
    for c, u in zip(cols, units):
        if u not in UNITS:
            raise DaidalusFormatError(f"{p}:{uline}: unknown unit [{u}] for column {c}")
    return _Layout(p, cols, units, index, latlon, polar, need, uline), body_at


def read_daa(path: str | Path) -> Encounter:
    """The whole file at once (any row order; ``read_daa_parts`` for files too big for memory)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise DaidalusFormatError(f"{p}: cannot read: {exc.strerror}") from None
    lay, body_at = _layout(p, text)
    body = text[body_at:]
    # pandas' parser has a fixed cost: below some 700 rows the line-by-line reader is the faster (same numbers)
    parsed = _parse_body_pandas(body, len(lay.cols)) if lay.index["name"] == 0 and \
        body.count("\n") > _PANDAS_MIN_ROWS else None
    if parsed is None:
        rows = [(lay.units_line + i + 1, ln) for i, ln in enumerate(body.splitlines())
                if (s := ln.lstrip()) and s[0] != "#"]
        parsed = _parse_rows(p, rows, lay.cols, lay.index["name"], lay.need)
    names, data = parsed
    return _encounter(lay, names, data, lambda row: _data_line(text, lay.units_line, row))


PART_BYTES = 4 * 2 ** 20  # read_daa_parts: text read at a time (peak memory is some 50× it: 4 MB → 240 MB)


def read_daa_parts(path: str | Path, part_bytes: int | None = None):
    """The file as consecutive encounters of whole time steps, each from about ``part_bytes`` of text, so memory
    stays bounded whatever the file's size. A file no bigger than that is one part, ``read_daa``'s; a bigger one
    must list its rows in time order (DAIDALUS's own file walker needs them grouped by time)."""
    p = Path(path)
    part_bytes = part_bytes or PART_BYTES
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise DaidalusFormatError(f"{p}: cannot read: {exc.strerror}") from None
    if size <= part_bytes:
        yield read_daa(p)
        return
    decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
    with open(p, "rb") as f:
        pending = decoder.decode(f.read(part_bytes))
        lay, body_at = _layout(p, pending)
        pending, lineno = pending[body_at:], lay.units_line + 1  # the line number pending starts at
        time_col = lay.index["time"]
        last_t, eof, emitted = -math.inf, False, False
        while True:
            if not eof:
                block = f.read(part_bytes)
                eof = not block
                pending += decoder.decode(block, final=eof)
            cut = len(pending) if eof else pending.rfind("\n") + 1  # whole lines only
            if not eof and cut == 0:
                if len(pending) > 4 * part_bytes:
                    raise DaidalusFormatError(f"{p}:{lineno}: a line longer than {4 * part_bytes} bytes")
                continue
            lines = pending[:cut].splitlines(keepends=True)
            at = [j for j, ln in enumerate(lines) if (s := ln.lstrip()) and s[0] != "#"]
            if not at:
                if eof:
                    if not emitted:
                        raise DaidalusFormatError(f"{p}: no data rows after the header and units lines")
                    return
                pending, lineno = pending[cut:], lineno + len(lines)
                continue
            rows = [(lineno + j, lines[j].rstrip("\r\n")) for j in at]
            names, data = _parse_rows(p, rows, lay.cols, lay.index["name"], lay.need)
            t = data[:, time_col]
            back = np.flatnonzero(np.diff(np.concatenate([[last_t], t])) < 0)
            if len(back):
                r = int(back[0])
                raise DaidalusFormatError(
                    f"{p}:{rows[r][0]}: time {t[r]:g} after {(last_t if r == 0 else t[r - 1]):g}: a file over "
                    f"{part_bytes // 2 ** 20} MB is read in parts and must list its rows in time order")
            # the last time step may go on in the text not read yet: keep it for the next part
            k = len(t) if eof else int(np.flatnonzero(t != t[-1])[-1]) + 1 if (t != t[-1]).any() else 0
            if k == 0:  # one time step bigger than a part: read on
                if len(pending) > 4 * part_bytes:
                    raise DaidalusFormatError(f"{p}:{rows[0][0]}: a time step of more than {4 * part_bytes} bytes")
                continue
            yield _encounter(lay, names[:k], data[:k], lambda row, rows=rows: rows[row][0])
            emitted, last_t = True, float(t[k - 1])
            if k == len(t):
                if eof:
                    return
                pending, lineno = pending[cut:], lineno + len(lines)
            else:
                j = at[k]
                pending, lineno = "".join(lines[j:]) + pending[cut:], lineno + j


def _encounter(lay: _Layout, names: np.ndarray, data: np.ndarray, line_of) -> Encounter:
    """The encounter of parsed rows (SI), each row's state checked; ``line_of(row)``: its file line."""
    p, index = lay.path, lay.index
    n = len(names)
    scale = np.array([UNITS[u] for u in lay.units])

    def col(name: str) -> np.ndarray:
        k = index[name]
        return data[:, k] * scale[k]

    if lay.polar:
        trk = np.radians(col("trk"))
        gs = col("gs")
        v_east, v_north, v_up = gs * np.sin(trk), gs * np.cos(trk), col("vs")
    else:
        v_east, v_north, v_up = col("vx"), col("vy"), col("vz")
    latlon = lay.latlon
    _check_plausible(p, line_of, {"time": col("time"), "alt": col("alt"), "v_east": v_east, "v_north": v_north,
                                  "v_up": v_up, **({"lat": col("lat"), "lon": col("lon")} if latlon else
                                                   {"sx": col("sx"), "sy": col("sy")})})
    nan = np.full(n, np.nan)
    alerter = np.nan_to_num(col("alerter"), nan=1).astype(int) if "alerter" in index else np.ones(n, dtype=int)
    std = {c: col(c) for c in lay.cols if c.endswith("_std")}
    air_east = air_north = None
    if "heading" in index and "airspeed" in index:
        hdg = np.radians(col("heading"))
        tas = col("airspeed")
        air_east, air_north = tas * np.sin(hdg), tas * np.cos(hdg)
    return Encounter(
        air_east=air_east, air_north=air_north,
        path=str(p), names=names, time_s=col("time"),
        lat_deg=col("lat") if latlon else nan, lon_deg=col("lon") if latlon else nan,
        x_m=nan if latlon else col("sx"), y_m=nan if latlon else col("sy"), alt_m=col("alt"),
        v_east=v_east, v_north=v_north, v_up=v_up, alerter=alerter, std=std, latlon=latlon)


# What no aircraft state can be (SI): beyond these a value is a unit or typing error, not a position or speed.
_PLAUSIBLE = {"time": 1e9, "alt": 1e6, "v_east": 1e4, "v_north": 1e4, "v_up": 1e4, "lat": 90.0, "lon": 360.0,
              "sx": 1e8, "sy": 1e8}


def _check_plausible(p: Path, line_of, values: dict[str, np.ndarray]) -> None:
    """Every row's state finite and within :data:`_PLAUSIBLE`; else an error naming the line and the column."""
    for name, v in values.items():
        bad = ~(np.abs(v) <= _PLAUSIBLE[name])  # NaN fails too
        if bad.any():
            row = int(np.argmax(bad))
            raise DaidalusFormatError(f"{p}:{line_of(row)}: {name} = {float(v[row]):.6g} (SI "
                                      f"units) is not a plausible value (|{name}| ≤ {_PLAUSIBLE[name]:g})")


def _data_line(text: str, units_line: int, row: int) -> int:
    """The file line of data row ``row`` (comments and blank lines skipped)."""
    k = -1
    for lineno, line in enumerate(text.splitlines(), 1):
        if lineno <= units_line or not (s := line.lstrip()) or s[0] == "#":
            continue
        k += 1
        if k == row:
            return lineno
    return units_line + row + 1


def write_daa(path: str | Path, names, time_s, lat_deg, lon_deg, alt_m, v_east, v_north, v_up) -> None:
    """Write the lat/lon vx/vy/vz layout (deg, ft, knot, fpm), the first row of each time step the ownship."""
    with open(path, "w", encoding="utf-8") as f:
        f.write("NAME, lat, lon, alt, vx, vy, vz, time\n")
        f.write("[none], [deg], [deg], [ft], [knot], [knot], [fpm], [s]\n")
        k, fpm = 3600.0 / 1852.0, 60.0 / 0.3048
        for row in zip(names, lat_deg, lon_deg, alt_m, v_east, v_north, v_up, time_s):
            nm, la, lo, al, ve, vn, vu, t = row
            f.write(f"{nm}, {la:.10f}, {lo:.10f}, {al / 0.3048:.6f}, {ve * k:.6f}, {vn * k:.6f}, "
                    f"{vu * fpm:.6f}, {t:.6f}\n")


# -- .conf -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ConfValue:
    raw: str
    value: float | None  # SI (angles in degrees), None for non-numeric values
    unit: str
    line: int


# What DAIDALUS's setters refuse (DaidalusParameters: isPositive / isNonNegative; it logs an error and keeps the
# value it had): here an error at the line, not a silent default.
_POSITIVE_KEYS = frozenset({"lookahead_time", "max_alt", "step_hdir", "step_hs", "step_vs", "step_alt"})
_NON_NEGATIVE_KEYS = frozenset({
    "min_hs", "max_hs", "min_alt", "horizontal_accel", "vertical_accel", "turn_rate", "bank_angle", "vertical_rate",
    "horizontal_nmac", "vertical_nmac", "recovery_stability_time", "hysteresis_time", "persistence_time",
    "persistence_preferred_hdir", "persistence_preferred_hs", "persistence_preferred_vs", "persistence_preferred_alt"})


def _check_conf_number(key: str, raw: str, value: float, where: str) -> None:
    if not math.isfinite(value):
        raise DaidalusFormatError(f"{where}: {key}: {raw!r} is not a finite number")
    if key.lower() in _POSITIVE_KEYS and not value > 0:
        raise DaidalusFormatError(f"{where}: {key} must be above 0 (DAIDALUS refuses it too), got {raw}")
    if key.lower() in _NON_NEGATIVE_KEYS and value < 0:
        raise DaidalusFormatError(f"{where}: {key} must not be negative (DAIDALUS refuses it too), got {raw}")


def read_conf(path: str | Path) -> dict[str, ConfValue]:
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise DaidalusFormatError(f"{p}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise DaidalusFormatError(f"{p}:{line}: not UTF-8 text (byte 0x{raw[exc.start]:02x})") from None
    out: dict[str, ConfValue] = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, eq, rest = line.partition("=")
        if not eq:
            raise DaidalusFormatError(f"{p}:{lineno}: expected 'key = value [unit]', got {line!r}")
        key, rest = key.strip(), rest.strip()
        m = re.fullmatch(r"(.*?)\s*\[([^\]]*)\]", rest)
        raw, unit = (m.group(1), m.group(2)) if m else (rest, "")
        value = None
        try:
            value = float(raw)
        except ValueError:
            if unit:  # a unit promises a number
                raise DaidalusFormatError(f"{p}:{lineno}: {key}: {raw!r} is not a number") from None
        if value is not None:
            _check_conf_number(key, raw, value, f"{p}:{lineno}")
            value = to_si(value, unit, f"{p}:{lineno}: {key}")
        out[key.lower()] = ConfValue(raw, value, unit, lineno)
    return out
