"""Readers: CSV, GPX, bundled cycles, and the errors for bad input."""

import numpy as np
import pytest

import emsopt
from emsopt.errors import InvalidRouteError, UnknownNameError
from emsopt.readers import geodesic_distance_m


def test_vincenty_reference_distance():
    # Vincenty (1975) / Geoscience Australia test: Flinders Peak -> Buninyong, 54972.271 m
    lat1 = -(37 + 57 / 60 + 3.72030 / 3600)
    lon1 = 144 + 25 / 60 + 29.52440 / 3600
    lat2 = -(37 + 39 / 60 + 10.15610 / 3600)
    lon2 = 143 + 55 / 60 + 35.38390 / 3600
    assert geodesic_distance_m(lat1, lon1, lat2, lon2) == pytest.approx(54972.271, abs=1e-3)


def test_csv_time_based_and_distance_based(tmp_path):
    f = tmp_path / "c.csv"
    f.write_text("time_s,speed_kmh,grade_pct\n0,0,0\n1,3.6,1\n2,7.2,1\n3,7.2,1\n4,0,0\n")
    r = emsopt.read_csv(f)
    assert r.length_m == pytest.approx(0.5 + 1.5 + 2.0 + 1.0)
    g = tmp_path / "d.csv"
    g.write_text("distance_m,speed_mps,elevation_m,dwell_s\n0,0,0,5\n100,10,1,0\n200,0,2,30\n")
    r = emsopt.read_csv(g)
    assert r.dwell_time_s == 35.0
    assert r.moving_time_s == pytest.approx(2 * 100 / 10 + 2 * 100 / 10)
    assert r.z_m[-1] == 2.0


@pytest.mark.parametrize(
    "text, match",
    [
        ("time_s,speed_mps\n0,1\n1,nan\n", "not finite|finite number"),
        ("time_s,speed_mps\n0,1\n1,-2\n", "negative speed"),
        ("time_s,speed_mps\n0,1\n0,2\n", "time does not increase"),
        ("time_s,speed_mps\n0,1\n", "at least 2"),
        ("", "empty CSV"),
        ("time_s,speed_mps\n0,1\n1,abc\n", "not a number"),
        ("time_s,speed_mps\n0,1\n1\n", "fields"),
        ("time,speed\n0,1\n1,1\n", "not a header of known columns"),
        ("time_s,sped_mps\n0,1\n1,1\n", "unknown column .sped_mps. .did you mean .speed_mps.?."),
        ("distance_m,speed_mps\n0,1\n0,1\n", "distance does not increase"),
        ("distance_m,speed_mps\n0,0\n10,0\n", "speed is 0 at both ends"),
        ("distance_m,speed_mps,elevation_m\n0,1,0\n10,1,20\n", "elevation changes"),
    ],
)
def test_bad_csv_raises_invalid_route(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InvalidRouteError, match=match):
        emsopt.read_csv(f)


GPX_HEAD = '<?xml version="1.0"?><gpx version="1.1" creator="t" xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>'
GPX_TAIL = "</trkseg></trk></gpx>"


def _gpx(points):
    return GPX_HEAD + "".join(points) + GPX_TAIL


def test_gpx_with_timestamps_stops_and_elevation(tmp_path):
    pts = []
    lat0, lon0 = 48.85, 2.35
    t = 0
    # 0.001 deg of latitude is about 111 m; move 10 points at ~11 m/s, stand 20 s, move again
    lats = (
        [lat0 + 0.0001 * i for i in range(10)]
        + [lat0 + 0.0009] * 3
        + [lat0 + 0.0009 + 0.0001 * i for i in range(1, 6)]
    )
    for i, lat in enumerate(lats):
        pts.append(
            f'<trkpt lat="{lat}" lon="{lon0}"><ele>{30 + 0.1 * i}</ele>'
            f"<time>2024-01-01T00:{t // 60:02d}:{t % 60:02d}Z</time></trkpt>"
        )
        t += 1 if not (9 <= i < 11) else 10
    f = tmp_path / "t.gpx"
    f.write_text(_gpx(pts))
    r = emsopt.read_gpx(f, smoothing_m=0)
    assert r.stop_s_m.size == 1
    assert r.dwell_time_s == pytest.approx(21.0)  # legs 9-10, 10-11 (10 s each), 11-12 (1 s)
    dx = geodesic_distance_m(lats[0], lon0, lats[-1], lon0)
    assert r.length_m == pytest.approx(dx, rel=1e-3)
    assert r.lat_deg is not None


def test_gpx_cruise_speed_and_missing_elevation(tmp_path):
    pts = [f'<trkpt lat="{48.85 + 0.001 * i}" lon="2.35"><ele>{i}</ele></trkpt>' for i in range(5)]
    f = tmp_path / "c.gpx"
    f.write_text(_gpx(pts))
    with pytest.raises(InvalidRouteError, match="cruise"):
        emsopt.read_gpx(f)
    r = emsopt.read_gpx(f, cruise_speed_kmh=36.0)
    assert np.allclose(r.v_mps, 10.0)
    assert r.moving_time_s == pytest.approx(r.length_m / 10.0)
    g = tmp_path / "noele.gpx"
    g.write_text(
        _gpx(['<trkpt lat="48.85" lon="2.35"></trkpt>', '<trkpt lat="48.86" lon="2.35"></trkpt>'])
    )
    with pytest.raises(InvalidRouteError, match="no elevation"):
        emsopt.read_gpx(g, cruise_speed_kmh=30)


def test_malformed_gpx(tmp_path):
    f = tmp_path / "m.gpx"
    f.write_text("<gpx><trk><trkseg><trkpt lat=")
    with pytest.raises(InvalidRouteError, match="malformed GPX"):
        emsopt.read_gpx(f)


def test_unknown_cycle_names_the_valid_ones():
    with pytest.raises(UnknownNameError, match="udds"):
        emsopt.load_cycle("nope")


def test_one_point_and_empty_routes():
    with pytest.raises(InvalidRouteError, match="at least 2"):
        emsopt.from_cycle([0.0], [1.0])
    with pytest.raises(InvalidRouteError, match="at least 2"):
        emsopt.from_profile([], [])


def test_gpx_with_a_speed_per_point(tmp_path):
    head = '<?xml version="1.0"?><gpx version="1.0" creator="t" xmlns="http://www.topografix.com/GPX/1/0"><trk><trkseg>'
    pts = "".join(
        f'<trkpt lat="{48.85 + 0.001 * i}" lon="2.35"><ele>{10 + i}</ele><speed>{8 + i}</speed></trkpt>'
        for i in range(4)
    )
    f = tmp_path / "s.gpx"
    f.write_text(head + pts + "</trkseg></trk></gpx>")
    r = emsopt.read_gpx(f, smoothing_m=0)
    assert np.allclose(r.v_mps, [8, 9, 10, 11])
    assert r.z_m[-1] - r.z_m[0] == pytest.approx(3.0)


def test_the_fast_csv_reader_reads_what_the_exact_reader_reads(tmp_path):
    """readers._fast_columns (pandas' C parser) and _exact_columns (the csv module, field by
    field) give the same columns on plain files with blank rows, comment rows, CRLF line ends,
    spaces after commas and rows of empty fields; files the fast reader does not take (quoted
    fields, a bad number) go to the exact one, whose error names the row and column."""
    from emsopt.readers import _exact_columns, _fast_columns

    rng = np.random.default_rng(7)
    for trial in range(20):
        n = int(rng.integers(2, 300))
        t = np.cumsum(rng.uniform(0.5, 2.0, n))
        v = np.maximum(rng.normal(5, 4, n), 0).round(int(rng.integers(0, 7)))
        lines = ["time_s, speed_mps"] + [f"{float(a)!r},{' ' * (i % 3)}{float(b)!r}" for i, (a, b)
                                         in enumerate(zip(t, v))]  # fmt: skip
        for _ in range(int(rng.integers(0, 5))):
            lines.insert(int(rng.integers(1, len(lines))), str(rng.choice(["", "# note", " , ",
                                                                          "#,1"])))  # fmt: skip
        text = ("\r\n" if trial % 2 else "\n").join(lines) + "\n"
        fast = _fast_columns(text, "t.csv")
        exact = _exact_columns(text, "t.csv")
        assert fast is not None and fast.keys() == exact.keys()
        for k in exact:
            assert np.array_equal(fast[k], exact[k]), (trial, k)
    quoted = 'time_s,speed_mps\n0,"1.5"\n1,2\n'
    assert _fast_columns(quoted, "q.csv") is None
    assert np.array_equal(_exact_columns(quoted, "q.csv")["speed_mps"], [1.5, 2.0])
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,speed_mps\n0,1\n1,2\n2,x3\n3,4\n")
    with pytest.raises(emsopt.InvalidRouteError, match="row 4, column 'speed_mps': 'x3'"):
        emsopt.read_csv(bad)
    short = tmp_path / "short.csv"
    short.write_text("time_s,speed_mps\n0,1\n1\n2,2\n")
    with pytest.raises(emsopt.InvalidRouteError, match="row 3 has 1 fields"):
        emsopt.read_csv(short)


def _timed_track(stamps, ns='xmlns="http://www.topografix.com/GPX/1/1"', extra=""):
    """A track north along a meridian, 0.0002 deg (about 22 m) a leg, the third leg standing."""
    lats = [48.85, 48.8502, 48.8504, 48.8504, 48.8506, 48.8508][: len(stamps)]
    pts = "".join(
        f'<trkpt lat="{lat}" lon="2.35"><ele>30</ele><time>{t}</time>{extra}</trkpt>'
        for lat, t in zip(lats, stamps)
    )
    return f'<?xml version="1.0"?><gpx version="1.1" {ns}><trk><trkseg>{pts}</trkseg></trk></gpx>'


def test_gpx_times_with_offsets_and_fractions_and_any_namespace(tmp_path):
    """The streamed reader (issue 17 item 3): ISO 8601 times in any offset and with fractions
    of a second. The standstill leg (points 2 to 3) lasts 12.5 s across a change of offset
    (10:00:05.5+02:00 is 08:00:05.5Z), so the route's dwell is 12.5 s; the namespace (GPX 1.1,
    1.0 or none) does not matter."""
    stamps = ["2024-05-01T08:00:00Z", "2024-05-01T08:00:02.5Z", "2024-05-01T10:00:05.5+02:00",
              "2024-05-01T08:00:18Z", "2024-05-01T08:00:19.5Z", "2024-05-01T08:00:20.5Z"]  # fmt: skip
    for ns in ('xmlns="http://www.topografix.com/GPX/1/1"',
               'xmlns="http://www.topografix.com/GPX/1/0"', ""):  # fmt: skip
        f = tmp_path / "t.gpx"
        f.write_text(_timed_track(stamps, ns))
        r = emsopt.read_gpx(f, smoothing_m=0)
        assert r.dwell_time_s == pytest.approx(12.5, abs=1e-9)
        assert r.length_m == pytest.approx(4 * 22.24, rel=1e-2)  # four moving legs
        assert r.stop_s_m.size == 1


def test_gpx_route_points_with_speeds_and_what_is_not_a_speed(tmp_path):
    """GPX 1.0 route points (<rtept>, read where there is no track) with a <speed> [m/s] each;
    a comment and an extension's own <speed> inside a point are not the point's speed."""
    pts = "".join(
        f'<rtept lat="{48.85 + 0.001 * i}" lon="2.35"><ele>30</ele><!-- <speed>99</speed> -->'
        f"<speed>{v}</speed><extensions><x:speed xmlns:x='urn:x'>77</x:speed></extensions>"
        "</rtept>"
        for i, v in enumerate([5.0, 10.0, 10.0, 5.0])
    )
    f = tmp_path / "r.gpx"
    f.write_text(
        f'<gpx version="1.0" xmlns="http://www.topografix.com/GPX/1/0"><rte>{pts}</rte></gpx>'
    )
    r = emsopt.read_gpx(f, smoothing_m=0)
    assert r.v_mps.max() == pytest.approx(10.0) and r.v_mps.min() == pytest.approx(5.0)
    # three legs of about 111 m at the mean of their ends' speeds (trapezoid in distance)
    assert r.length_m == pytest.approx(333.6, rel=1e-2)


@pytest.mark.parametrize("point, match", [
    ('<trkpt lon="2.35"><ele>1</ele></trkpt>', "point 1 has no 'lat'"),
    ('<trkpt lat="x48" lon="2.35"><ele>1</ele></trkpt>', "latitude of point 1 is 'x48'"),
    ('<trkpt lat="48.9" lon="2.35"><ele>1</ele><time>yesterday</time></trkpt>',
     "time of point 1 is 'yesterday'"),
])  # fmt: skip
def test_gpx_points_that_cannot_be_read_are_named(tmp_path, point, match):
    first = '<trkpt lat="48.85" lon="2.35"><ele>1</ele><time>2024-05-01T08:00:00Z</time></trkpt>'
    f = tmp_path / "b.gpx"
    f.write_text(_gpx([first, point]))
    with pytest.raises(InvalidRouteError, match=match):
        emsopt.read_gpx(f, cruise_speed_kmh=30)
