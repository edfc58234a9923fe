"""DAIDALUS file formats: reading both .daa layouts, .conf files, and clear errors on malformed ones."""

import subprocess
import sys

import numpy as np
import pytest

from daa_service.detection import alerting, daidalus
from daa_service.detection.daidalus import DaidalusFormatError

from conftest import ROOT

REF = ROOT / "tests" / "daidalus"
GOOD_DAA = """NAME, lat, lon, alt, vx, vy, vz, time
[none], [deg], [deg], [ft], [knot], [knot], [fpm], [s]
Own, 40.0, -74.0, 1000.0, 0.0, 100.0, 0.0, 0.0
Intr, 40.1, -74.0, 1000.0, 0.0, -100.0, 0.0, 0.0
"""


@pytest.fixture(autouse=True, params=["pandas", "line by line"])
def reader(request, monkeypatch):
    """Every test with both readers: pandas' C parser (used for large files) and the line-by-line one."""
    monkeypatch.setattr(daidalus, "_PANDAS_MIN_ROWS", 0 if request.param == "pandas" else 10 ** 9)
    return request.param


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_the_vxyz_layout_in_si(tmp_path):
    enc = daidalus.read_daa(write(tmp_path, "a.daa", GOOD_DAA))
    assert list(enc.names) == ["Own", "Intr"]
    assert enc.alt_m[0] == pytest.approx(304.8)
    assert enc.v_north[0] == pytest.approx(100 * 1852 / 3600)
    assert enc.alerter.tolist() == [1, 1]


def test_reads_the_track_layout_with_wind_and_sum_columns():
    enc = daidalus.read_daa(REF / "scenarios" / "C1_0_120_W.daa")
    own = 0
    assert enc.v_north[own] == pytest.approx(120.000051 * 1852 / 3600)  # trk 0
    assert enc.air_east is not None and enc.air_east[own] > 0  # heading 4.9°: the wind is from the east side
    enc = daidalus.read_daa(REF / "scenarios" / "H1_SUM.daa")
    assert enc.std["s_ew_std"][0] == pytest.approx(0.02024838 * 1852)


def test_steps_pick_the_first_aircraft_or_a_named_ownship(tmp_path):
    enc = daidalus.read_daa(write(tmp_path, "a.daa", GOOD_DAA))
    (t, own, traffic), = list(enc.steps())
    assert (t, own, traffic.tolist()) == (0.0, 0, [1])
    (t, own, traffic), = list(enc.steps("Intr"))
    assert (own, traffic.tolist()) == (1, [0])
    assert list(enc.steps("Nobody")) == []


def test_write_daa_round_trips(tmp_path):
    enc = daidalus.read_daa(REF / "scenarios" / "H1.daa")
    out = tmp_path / "rt.daa"
    daidalus.write_daa(out, enc.names, enc.time_s, enc.lat_deg, enc.lon_deg, enc.alt_m, enc.v_east, enc.v_north,
                       enc.v_up)
    back = daidalus.read_daa(out)
    assert list(back.names) == list(enc.names)
    for a in ("time_s", "lat_deg", "lon_deg", "alt_m", "v_east", "v_north", "v_up"):
        np.testing.assert_allclose(getattr(back, a), getattr(enc, a), rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("text, fragment", [
    (GOOD_DAA.replace(" vz,", " vq,"), "missing column(s) vz"),
    (GOOD_DAA.replace("[fpm]", "[furlongs]"), "unknown unit [furlongs]"),
    (GOOD_DAA.replace("-100.0", "fast"), ":4: column vy: 'fast' is not a number"),
    (GOOD_DAA.replace(", 0.0\nIntr", "\nIntr"), ":3: 7 values for 8 columns"),
    ("NAME lat\n", "no header and units lines"),
    ("\n".join(GOOD_DAA.splitlines()[:2]) + "\n", "no data rows after the header and units lines"),
    (GOOD_DAA.replace("Intr, 40.1, -74.0, 1000.0", "Intr, 40.1, -74.0, 1e308"), ":4: alt = 3.048e+307 (SI units) is not a plausible"),
    (GOOD_DAA.replace("Own, 40.0,", "Own, 95.0,"), ":3: lat = 95 (SI units) is not a plausible"),
    (GOOD_DAA.replace("0.0, -100.0, 0.0, 0.0", "0.0, nan, 0.0, 0.0"), ":4: v_north = nan (SI units) is not a plausible"),
])
def test_malformed_daa_names_file_and_line(tmp_path, text, fragment):
    p = write(tmp_path, "bad.daa", text)
    with pytest.raises(DaidalusFormatError) as exc:
        daidalus.read_daa(p)
    assert fragment in str(exc.value) and str(p) in str(exc.value)


CONF = (REF / "configs" / "DO_365A_no_SUM.conf").read_text()


@pytest.mark.parametrize("edit, fragment", [
    (("lookahead_time = 180.0 [s]", "lookahead_time = soon [s]"), "lookahead_time: 'soon' is not a number"),
    (("hysteresis_time = 5.0 [s]", "hysteresis_time = 5.0 [fortnight]"), "unknown unit [fortnight]"),
    (("DWC_Phase_I_load_core_detection_det_1 = gov.nasa.larcfm.ACCoRD.WCV_TAUMOD",
      "DWC_Phase_I_load_core_detection_det_1 = gov.nasa.larcfm.ACCoRD.WCV_TEP"), "only WCV_TAUMOD, CD3D"),
    (("DWC_Phase_I_load_core_detection_det_1 = gov.nasa.larcfm.ACCoRD.WCV_TAUMOD",
      "DWC_Phase_I_load_core_detection_det_1 = gov.nasa.larcfm.ACCoRD.TCAS3D"), "no DWC_Phase_I_det_1_TCAS_level_1"),
    (("DWC_Phase_I_det_2_WCV_ZTHR = 450.0 [ft]\n", ""), "missing key DWC_Phase_I_det_2_WCV_ZTHR"),
    (("alerting_m = 2", "alerting_m 2"), "expected 'key = value [unit]'"),
    (("DWC_Phase_I_det_1_WCV_ZTHR = 700.0 [ft]", "DWC_Phase_I_det_1_WCV_ZTHR = NaN [ft]"),
     "WCV_ZTHR: 'NaN' is not a finite number"),
    (("DWC_Phase_I_det_1_WCV_DTHR = 0.66 [nmi]", "DWC_Phase_I_det_1_WCV_DTHR = -0.66 [nmi]"),
     "WCV_DTHR: -1222.32 is negative"),
    # what DAIDALUS's own setters refuse (isPositive / isNonNegative): an error at the line, not a silent default
    (("lookahead_time = 180.0 [s]", "lookahead_time = -5 [s]"), "lookahead_time must be above 0"),
    (("lookahead_time = 180.0 [s]", "lookahead_time = inf [s]"), "lookahead_time: 'inf' is not a finite number"),
    (("hysteresis_time = 5.0 [s]", "hysteresis_time = -1.0 [s]"), "hysteresis_time must not be negative"),
])
def test_malformed_conf_names_file_and_line(tmp_path, edit, fragment):
    assert edit[0] in CONF
    p = write(tmp_path, "bad.conf", CONF.replace(edit[0], edit[1], 1))
    with pytest.raises(DaidalusFormatError) as exc:
        alerting.load_conf(p)
    assert fragment in str(exc.value) and str(p) in str(exc.value)


def test_a_conf_that_is_not_utf8_names_its_line(tmp_path):
    p = tmp_path / "latin1.conf"
    p.write_bytes(CONF.replace("# Bands Parameters", "# Bands Param\xe8tres").encode("latin-1"))
    with pytest.raises(DaidalusFormatError, match=r"latin1.conf:3: not UTF-8 text \(byte 0xe8\)"):
        alerting.load_conf(p)


def test_conf_loads_alerters_levels_and_filters():
    cfg = alerting.load_conf(REF / "configs" / "DO_365B_no_SUM.conf")
    assert cfg.lookahead_s == 180.0 and cfg.alerting_m == 2 and cfg.alerting_n == 4
    a = cfg.alerters[0]
    assert a.name == "DWC_Phase_I" and a.most_severe >= 3
    assert a.levels[1].detector.dthr_m == pytest.approx(0.66 * 1852)
    assert a.corrective_level() == 2 and a.levels[1].region == "MID"


def test_cli_exits_non_zero_with_the_file_and_line(tmp_path):
    p = write(tmp_path, "bad.daa", GOOD_DAA.replace("-100.0", "fast"))
    run = subprocess.run([sys.executable, "-m", "daa_service", "alerting", "--conf",
                          str(REF / "configs" / "DO_365A_no_SUM.conf"), str(p), "-o", str(tmp_path / "o.csv")],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert f"{p}:4" in run.stderr and "not a number" in run.stderr


def test_closed_form_projection_equals_pymap3d_on_the_daidalus_sphere():
    from daa_service import geo

    rng = np.random.default_rng(3)
    lat0, lon0 = rng.uniform(-70, 70, 500), rng.uniform(-180, 180, 500)
    lat, lon = lat0 + rng.normal(0, 1.0, 500), lon0 + rng.normal(0, 1.0, 500)
    a = np.array(geo.sphere_tangent_en(lat0, lon0, lat, lon))
    b = np.array(geo.sphere_tangent_en_pymap3d(lat0, lon0, lat, lon))
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_a_short_row_and_a_long_row_do_not_cancel_out(tmp_path):
    text = GOOD_DAA.replace("1000.0, 0.0, 100.0, 0.0, 0.0", "1000.0, 0.0, 100.0, 0.0") \
        .replace("-100.0, 0.0, 0.0", "-100.0, 0.0, 0.0, 7.0")
    with pytest.raises(DaidalusFormatError, match=":3: 7 values for 8 columns"):
        daidalus.read_daa(write(tmp_path, "bad.daa", text))


@pytest.mark.parametrize("scenario", sorted(p.name for p in (REF / "scenarios").glob("*.daa")))
def test_the_fast_reader_reads_what_the_careful_one_does(scenario, monkeypatch):
    """pandas' C parser (the fast path) against the line-by-line reader that names bad lines."""
    monkeypatch.setattr(daidalus, "_PANDAS_MIN_ROWS", 0)
    fast = daidalus.read_daa(REF / "scenarios" / scenario)
    monkeypatch.setattr(daidalus, "_parse_body_pandas", lambda body, width: None)
    careful = daidalus.read_daa(REF / "scenarios" / scenario)
    assert list(fast.names) == list(careful.names)
    for a in ("time_s", "lat_deg", "lon_deg", "x_m", "y_m", "alt_m", "v_east", "v_north", "v_up"):
        np.testing.assert_array_equal(getattr(fast, a), getattr(careful, a))  # bit for bit


def test_comment_lines_inside_the_rows_keep_line_numbers_right(tmp_path):
    text = GOOD_DAA.replace("\nIntr", "\n# a note\n\nIntr").replace("-100.0", "fast")
    with pytest.raises(DaidalusFormatError, match=":6: column vy: 'fast' is not a number"):
        daidalus.read_daa(write(tmp_path, "bad.daa", text))
    good = daidalus.read_daa(write(tmp_path, "good.daa", GOOD_DAA.replace("\nIntr", "\n# a note\n\nIntr")))
    assert list(good.names) == list(daidalus.read_daa(write(tmp_path, "plain.daa", GOOD_DAA)).names)


def test_chunked_threads_write_the_same_bytes_as_one_pass(tmp_path, monkeypatch):
    from daa_service.bench import synthetic_daa
    from daa_service.detection import chunks
    from daa_service.detection.daidalus_alerting import alerting_command

    daa = tmp_path / "t.daa"
    synthetic_daa(daa, intruders=30, steps=40)
    conf = str(REF / "configs" / "DO_365A_no_SUM.conf")
    monkeypatch.setattr(chunks, "workers", lambda: 1)
    alerting_command(conf, str(daa), str(tmp_path / "one.csv"), False, None)
    monkeypatch.setattr(chunks, "workers", lambda: 3)
    monkeypatch.setattr(chunks, "MIN_ROWS", 100)
    assert len(chunks.row_slices(30 * 40)) == 3
    alerting_command(conf, str(daa), str(tmp_path / "three.csv"), False, None)
    assert (tmp_path / "three.csv").read_bytes() == (tmp_path / "one.csv").read_bytes()


def test_rows_daidalus_would_not_write_are_not_written(tmp_path):
    """An intruder whose alerter index names no alerter gets no row; an aircraft listed twice in one time step
    counts once, with its last row (as DAIDALUS does)."""
    from daa_service.detection import daidalus_alerting

    text = """NAME, lat, lon, alt, vx, vy, vz, time, alerter
[none], [deg], [deg], [ft], [knot], [knot], [fpm], [s], [none]
Own, 40.0, -74.0, 1000.0, 0.0, 100.0, 0.0, 0.0, 1
Nobody, 40.1, -74.0, 1000.0, 0.0, -100.0, 0.0, 0.0, 7
Twice, 40.2, -74.0, 1000.0, 0.0, -100.0, 0.0, 0.0, 1
Twice, 40.05, -74.0, 1000.0, 0.0, -100.0, 0.0, 0.0, 1
"""
    p = write(tmp_path, "odd.daa", text)
    res = daidalus_alerting.run(daidalus.read_daa(p), alerting.load_conf(REF / "configs" / "DO_365A_no_SUM.conf"))
    assert list(res.traffic) == ["Twice"]
    assert abs(np.hypot(*res.s[0, :2]) - 0.05 * 111_195) < 200  # the last row: 0.05° north, not 0.2°


def test_a_dta_gives_its_alerter_to_the_aircraft_inside_it_through_the_hysteresis(tmp_path):
    """DAIDALUS's DTA over H1's closest approach (ownship 11.1 nmi north of its start at t = 200 s): the
    intruder (DO_365A alerts by the intruder's alerter) is inside the 4.2 nmi from t ≈ 174.8 s to 225.2 s, and
    its alerter is the DTA's — through the 2-of-4 and persistence — there, DWC_Phase_I's elsewhere."""
    from daa_service.detection import daidalus_alerting

    conf = (REF / "configs" / "DO_365A_no_SUM.conf").read_text()
    for old, new in (("dta_logic = 0", "dta_logic = 1"), ("dta_latitude = 0.0 [deg]", "dta_latitude = 34.0003 [deg]"),
                     ("dta_longitude = 0.0 [deg]", "dta_longitude = -117.0014 [deg]"),
                     ("dta_height = 2000.0 [ft]", "dta_height = 20000.0 [ft]")):
        assert old in conf
        conf = conf.replace(old, new)
    cfg = alerting.load_conf(write(tmp_path, "dta.conf", conf))
    assert cfg.dta is not None and cfg.dta.alerter == 2
    res = daidalus_alerting.run(daidalus.read_daa(REF / "scenarios" / "H1.daa"), cfg)
    by_t = dict(zip(res.time_s.tolist(), res.alerter.tolist()))
    assert all(a == 1 for t, a in by_t.items() if t <= 173.0)
    assert all(a == 2 for t, a in by_t.items() if 178.0 <= t <= 224.0)
    assert by_t[229.0] == 1  # out again, after the persistence
    off = alerting.load_conf(REF / "configs" / "DO_365A_no_SUM.conf")
    assert off.dta is None  # dta_logic = 0: DAIDALUS ignores the area


# -- big files in parts ---------------------------------------------------------------------------------------------
def test_a_file_read_in_parts_writes_the_same_bytes_as_in_one(tmp_path, monkeypatch):
    from daa_service.bench import synthetic_daa
    from daa_service.detection import daidalus_alerting

    daa = tmp_path / "t.daa"
    synthetic_daa(daa, intruders=12, steps=60)
    text = daa.read_text()
    lines = text.splitlines(keepends=True)
    daa.write_text("".join(lines[:40]) + "# a comment between rows\n\n" + "".join(lines[40:]))  # line numbers move
    conf = str(REF / "configs" / "DO_365A_no_SUM.conf")
    whole = daidalus_alerting.alerting_command(conf, str(daa), str(tmp_path / "whole.csv"), False, None)
    monkeypatch.setattr(daidalus, "PART_BYTES", 3000)  # a few time steps a part
    parts = daidalus_alerting.alerting_command(conf, str(daa), str(tmp_path / "parts.csv"), False, None)
    assert whole.parts == 1 and parts.parts > 10
    assert (whole.rows, whole.alerts, whole.time_steps, whole.traffic_aircraft) == \
        (parts.rows, parts.alerts, parts.time_steps, parts.traffic_aircraft) and whole.alerts > 0
    assert (tmp_path / "parts.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    # an error in a later part names its own line
    bad = lines[:40] + ["# a comment between rows\n", "\n"] + lines[40:]
    k = len(bad) - 30
    cells = bad[k].split(",")
    cells[3] = " 1e308"  # the altitude
    bad[k] = ",".join(cells)
    daa.write_text("".join(bad))
    with pytest.raises(daidalus.DaidalusFormatError, match=f":{k + 1}: alt = "):
        list(daidalus.read_daa_parts(daa))


def test_a_big_file_truncated_mid_line_or_out_of_time_order_is_a_line_error(tmp_path, monkeypatch):
    from daa_service.bench import synthetic_daa

    daa = tmp_path / "t.daa"
    synthetic_daa(daa, intruders=5, steps=50)
    lines = daa.read_text().splitlines(keepends=True)
    monkeypatch.setattr(daidalus, "PART_BYTES", 2000)
    daa.write_text("".join(lines)[:-25])  # the last row cut short
    with pytest.raises(daidalus.DaidalusFormatError, match=rf":{len(lines)}: \d+ values for \d+ columns"):
        list(daidalus.read_daa_parts(daa))
    swapped = lines[:2] + lines[2 + 6 * 10:2 + 6 * 20] + lines[2:2 + 6 * 10] + lines[2 + 6 * 20:]  # 10 steps back
    daa.write_text("".join(swapped))
    with pytest.raises(daidalus.DaidalusFormatError, match=rf":{2 + 6 * 10 + 1}: time .* in time order"):
        list(daidalus.read_daa_parts(daa))
