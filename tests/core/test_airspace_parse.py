"""Tests of covpath.airspace.parse: geozone files (EUROCAE ED-269, GeoJSON, ASTM F3548-21) -> ZoneSet."""

from __future__ import annotations

import copy
import json
from collections.abc import Callable, Iterator
from datetime import UTC, datetime, time
from typing import Any

import pytest
from implicitdict import ImplicitDict, StringBasedDateTime
from uas_standards.astm.f3548.v21 import api as f3548
from uas_standards.eurocae_ed269 import ED269Schema

from covpath.airspace.parse import FEET, MAX_BYTES, MAX_VERTICES, MAX_ZONES, read_zones
from covpath.airspace.zones import TimeWindow, ZoneSet
from covpath.errors import InputTooLarge, InvalidInput

# a square of about 700 m x 1100 m near Brussels airport, and a triangle beside it (lon, lat; closed)
SQUARE = [[4.46, 50.89], [4.47, 50.89], [4.47, 50.90], [4.46, 50.90], [4.46, 50.89]]
HOLE = [[4.464, 50.894], [4.466, 50.894], [4.466, 50.896], [4.464, 50.894]]
TRIANGLE = [[4.48, 50.89], [4.49, 50.89], [4.485, 50.895], [4.48, 50.89]]


def _closed(ring: list[list[float]]) -> tuple[tuple[float, float], ...]:
    return tuple((float(x), float(y)) for x, y in ring)


# ---------------------------------------------------------------------------------------------------
# documents


def ed269_doc() -> dict[str, Any]:
    """An ED-269 document: an airport CTR (feet, AMSL, two volumes, a schedule in CEST) and a
    permanent prohibited area (metres, AGL)."""
    return json.loads(json.dumps({
        "title": "Belgian UAS geographical zones (test extract)",
        "description": "two zones",
        "features": [
            {
                "identifier": "EBBR1",
                "country": "BEL",
                "name": "Brussels CTR",
                "type": "COMMON",
                "restriction": "REQ_AUTHORISATION",
                "restrictionConditions": ["authorisation by skeyes"],
                "region": 1,
                "reason": ["AIR_TRAFFIC"],
                "otherReasonInfo": "CTR",
                "regulationExemption": "NO",
                "uSpaceClass": "EUROCONTROL",
                "message": "Ask skeyes before flying",
                "zoneAuthority": [{"name": "skeyes", "service": "ATC", "email": "drones@skeyes.be",
                                   "purpose": "AUTHORIZATION", "intervalBefore": "P2D"}],
                "applicability": [{
                    "permanent": "NO",
                    "startDateTime": "2025-03-30T00:00:00Z",
                    "endDateTime": "2025-10-26T00:00:00+02:00",
                    "schedule": [
                        {"day": ["MON", "TUE", "WED", "THU", "FRI"], "startTime": "08:00:00.00+0200",
                         "endTime": "18:30:00.00+0200"},
                        {"day": ["SAT", "SUN"], "startTime": "01:00:00.00+0200",
                         "endTime": "05:00:00.00+0200"},
                    ],
                }],
                "geometry": [
                    {"uomDimensions": "FT", "lowerLimit": 0, "lowerVerticalReference": "AMSL",
                     "upperLimit": 1500, "upperVerticalReference": "AMSL",
                     "horizontalProjection": {"type": "Polygon", "coordinates": [SQUARE, HOLE]}},
                    {"uomDimensions": "FT", "lowerLimit": 0, "lowerVerticalReference": "AGL",
                     "upperLimit": 400, "upperVerticalReference": "AGL",
                     "horizontalProjection": {"type": "Circle", "center": [4.485, 50.9], "radius": 1000}},
                ],
                "extendedProperties": None,
            },
            {
                "identifier": "EBP42",
                "country": "BEL",
                "name": "Prison",
                "type": "COMMON",
                "restriction": "PROHIBITED",
                "reason": ["SENSITIVE"],
                "zoneAuthority": [{"name": "FOD Justitie"}],
                "applicability": [{"permanent": "YES"}],
                "geometry": [
                    {"uomDimensions": "M", "lowerLimit": 0, "lowerVerticalReference": "AGL",
                     "upperLimit": 120, "upperVerticalReference": "AGL",
                     "horizontalProjection": {"type": "Polygon", "coordinates": [TRIANGLE]}},
                ],
            },
        ],
    }))


def geojson_doc() -> dict[str, Any]:
    """A GeoJSON FeatureCollection: a polygon with a hole and a weekday schedule, a multipolygon, a
    circle (Point + radius_m), and a feature named only by its feature id."""
    return json.loads(json.dumps({
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [SQUARE, HOLE]},
             "properties": {"id": "stadium", "name": "Stadium", "restriction": "CONDITIONAL",
                            "lower_m": 0, "upper_m": 150, "reference": "AGL",
                            "start": "2025-06-01T10:00:00+02:00", "end": "2025-06-30T22:00:00+02:00",
                            "days": "SAT,SUN", "daily_start": "12:00+02:00", "daily_end": "23:30+02:00",
                            "message": "match days"}},
            {"type": "Feature", "id": "twin",
             "geometry": {"type": "MultiPolygon", "coordinates": [[SQUARE], [TRIANGLE]]},
             "properties": {"lower_m": 30, "lower_reference": "AGL", "upper_m": 200,
                            "upper_reference": "AMSL", "restriction": "NO_RESTRICTION"}},
            {"type": "Feature", "geometry": {"type": "Point", "coordinates": [4.5, 50.9, 30.0]},
             "properties": {"radius_m": 250, "upper_m": 120}},
            {"type": "Feature", "id": 7, "geometry": {"type": "Polygon", "coordinates": [TRIANGLE]},
             "properties": None},
        ],
    }))


def _t(value: str) -> f3548.Time:
    return f3548.Time(value=StringBasedDateTime(value), format=f3548.TimeFormat.RFC3339)


def _alt(value: float) -> f3548.Altitude:
    return f3548.Altitude(value=value, reference=f3548.AltitudeReference.W84, units=f3548.AltitudeUnits.M)


def f3548_volumes() -> list[f3548.Volume4D]:
    """Two Volume4D built with InterUSS's F3548 types: an open polygon and a circle."""
    poly = f3548.Polygon(vertices=[f3548.LatLngPoint(lng=x, lat=y) for x, y in SQUARE[:-1]])
    circle = f3548.Circle(center=f3548.LatLngPoint(lng=4.5, lat=50.9),
                          radius=f3548.Radius(value=300.0, units=f3548.RadiusUnits.M))
    return [
        f3548.Volume4D(volume=f3548.Volume3D(outline_polygon=poly, altitude_lower=_alt(90.0),
                                             altitude_upper=_alt(200.0)),
                       time_start=_t("2025-06-01T10:00:00Z"), time_end=_t("2025-06-01T10:30:00Z")),
        f3548.Volume4D(volume=f3548.Volume3D(outline_circle=circle, altitude_lower=_alt(100.0),
                                             altitude_upper=_alt(180.0)),
                       time_start=_t("2025-06-01T10:20:00Z")),
    ]


INTENT_ID = "2f4c8a7e-5b5d-4b6e-9c1a-3d2e1f0a9b8c"


def f3548_intent() -> f3548.OperationalIntent:
    vols = f3548_volumes()
    ref = f3548.OperationalIntentReference(
        id=INTENT_ID, manager="uss1", uss_availability=f3548.UssAvailabilityState.Normal, version=1,
        state=f3548.OperationalIntentState.Accepted, ovn="ovn-1", time_start=_t("2025-06-01T10:00:00Z"),
        time_end=_t("2025-06-01T10:30:00Z"), uss_base_url="https://uss1.example.com",
        subscription_id="0b4c8a7e-5b5d-4b6e-9c1a-3d2e1f0a9b8c")
    details = f3548.OperationalIntentDetails(volumes=vols[:1], off_nominal_volumes=vols[1:], priority=0)
    return f3548.OperationalIntent(reference=ref, details=details)


def dumps(doc: Any) -> bytes:
    return json.dumps(doc).encode()


def errors(data: Any, fmt: str | None = None) -> InvalidInput:
    """The InvalidInput that reading ``data`` raises (any other exception fails the test)."""
    with pytest.raises(InvalidInput) as info:
        read_zones(data, fmt)  # type: ignore[arg-type]
    return info.value


# ---------------------------------------------------------------------------------------------------
# good files


def test_the_test_documents_follow_the_standards_types() -> None:
    ImplicitDict.parse(ed269_doc(), ED269Schema)
    intent = json.loads(json.dumps(f3548_intent()))
    ImplicitDict.parse(intent, f3548.OperationalIntent)
    for v in json.loads(json.dumps(f3548_volumes())):
        ImplicitDict.parse(v, f3548.Volume4D)


def test_ed269() -> None:
    zs = read_zones(dumps(ed269_doc()), "ed269", name="belgium")
    assert isinstance(zs, ZoneSet)
    assert (zs.name, zs.source, zs.crs_epsg) == ("belgium", "ed269", 4326)
    assert [z.id for z in zs.zones] == ["EBBR1", "EBBR1#2", "EBP42"]
    ctr, circle, prison = zs.zones
    assert ctr.name == circle.name == "Brussels CTR"
    assert ctr.restriction == circle.restriction == "REQ_AUTHORISATION"
    assert ctr.message == "Ask skeyes before flying"
    assert ctr.polygons == ((_closed(SQUARE), _closed(HOLE)),) and ctr.circle is None
    assert (ctr.lower_m, ctr.lower_ref, ctr.upper_ref) == (0.0, "AMSL", "AMSL")
    assert ctr.upper_m == pytest.approx(1500 * 0.3048)
    assert circle.polygons == () and circle.circle is not None
    assert circle.circle.center == (4.485, 50.9)
    assert circle.circle.radius_m == pytest.approx(304.8)
    assert circle.upper_m == pytest.approx(121.92) and circle.upper_ref == "AGL"
    # the schedule, from CEST (+02:00) to UTC; the weekend's night period starts the day before in UTC
    start, end = datetime(2025, 3, 30, tzinfo=UTC), datetime(2025, 10, 25, 22, tzinfo=UTC)
    assert ctr.windows == circle.windows == (
        TimeWindow(start=start, end=end, days=("MON", "TUE", "WED", "THU", "FRI"),
                   daily_start=time(6, 0), daily_end=time(16, 30)),
        TimeWindow(start=start, end=end, days=("FRI", "SAT"), daily_start=time(23, 0),
                   daily_end=time(3, 0)),
    )
    w = ctr.windows[0]
    assert w.start is not None and w.start.tzinfo is UTC
    # Saturday 2025-06-07 01:30 CEST is Friday 23:30 UTC: in the weekend window
    assert ctr.active(datetime(2025, 6, 6, 23, 30, tzinfo=UTC), datetime(2025, 6, 6, 23, 31, tzinfo=UTC))
    assert not ctr.active(datetime(2025, 6, 7, 12, tzinfo=UTC), datetime(2025, 6, 7, 13, tzinfo=UTC))
    assert prison.restriction == "PROHIBITED" and prison.windows == ()
    assert (prison.lower_m, prison.upper_m, prison.lower_ref) == (0.0, 120.0, "AGL")
    assert prison.polygons == ((_closed(TRIANGLE),),)


def test_ed269_times_limits_and_codes_variants() -> None:
    doc = ed269_doc()
    feat = doc["features"][1]
    feat["restriction"] = "conditional"  # codes are case-insensitive
    feat["applicability"] = [
        {"permanent": "NO", "schedule": [
            {"day": ["ANY"], "startTime": "22:00", "endTime": "06:00"},  # no zone: UTC; past midnight
            {"day": ["MON"], "startTime": "00:30:00-01:00", "endTime": "24:00Z"},
        ]},
        {"permanent": "NO", "startDateTime": "2025-01-01T00:00:00+01:00"},
    ]
    feat["geometry"][0].pop("lowerLimit")
    feat["geometry"][0].pop("upperLimit")
    feat["geometry"][0]["upperVerticalReference"] = "WGS84"
    z = read_zones(dumps(doc)).zone("EBP42")
    assert z.restriction == "CONDITIONAL"
    assert (z.lower_m, z.lower_ref, z.upper_m, z.upper_ref) == (0.0, "AGL", 100_000.0, "WGS84")
    assert z.windows == (
        TimeWindow(days=None, daily_start=time(22, 0), daily_end=time(6, 0)),
        TimeWindow(days=("MON",), daily_start=time(1, 30), daily_end=time(0, 0)),
        TimeWindow(start=datetime(2024, 12, 31, 23, tzinfo=UTC)),
    )
    # one permanent applicability makes the zone permanent
    feat["applicability"].append({"permanent": "YES"})
    assert read_zones(dumps(doc)).zone("EBP42").windows == ()


def test_geojson() -> None:
    zs = read_zones(json.dumps(geojson_doc()))  # text works as well as bytes
    assert (zs.source, zs.crs_epsg, zs.name) == ("geojson", 4326, "zones")
    assert [z.id for z in zs.zones] == ["stadium", "twin", "zone-3", "7"]
    stadium, twin, circle, seven = zs.zones
    assert (stadium.name, stadium.restriction, stadium.message) == ("Stadium", "CONDITIONAL", "match days")
    assert stadium.polygons == ((_closed(SQUARE), _closed(HOLE)),)
    assert (stadium.lower_m, stadium.upper_m, stadium.lower_ref, stadium.upper_ref) == (0, 150, "AGL", "AGL")
    assert stadium.windows == (TimeWindow(
        start=datetime(2025, 6, 1, 8, tzinfo=UTC), end=datetime(2025, 6, 30, 20, tzinfo=UTC),
        days=("SAT", "SUN"), daily_start=time(10, 0), daily_end=time(21, 30)),)
    assert twin.polygons == ((_closed(SQUARE),), (_closed(TRIANGLE),))
    assert (twin.lower_m, twin.lower_ref, twin.upper_m, twin.upper_ref) == (30, "AGL", 200, "AMSL")
    assert twin.restriction == "NO_RESTRICTION" and not twin.enforced
    assert circle.circle is not None and circle.circle.center == (4.5, 50.9) and circle.circle.radius_m == 250
    assert (circle.restriction, circle.lower_m, circle.upper_m, circle.windows) == ("PROHIBITED", 0, 120, ())
    assert seven.upper_m == 100_000.0 and seven.polygons == ((_closed(TRIANGLE),),)


def test_geojson_feature_geometry_and_crs() -> None:
    feature = geojson_doc()["features"][0]
    zs = read_zones(dumps(feature))
    assert [z.id for z in zs.zones] == ["stadium"]
    bare = read_zones(dumps({"type": "MultiPolygon", "coordinates": [[TRIANGLE]]}))
    assert [z.id for z in bare.zones] == ["zone-1"] and bare.zones[0].polygons == ((_closed(TRIANGLE),),)
    # a legacy crs member: Belgian Lambert 72 metres, in both spellings
    square = [[150_000, 170_000], [150_500, 170_000], [150_500, 170_500], [150_000, 170_500],
              [150_000, 170_000]]
    for crs_name in ("EPSG:31370", "urn:ogc:def:crs:EPSG::31370"):
        doc = {"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": crs_name}},
               "features": [{"type": "Feature", "properties": {"id": "a"},
                             "geometry": {"type": "Polygon", "coordinates": [square]}}]}
        zs = read_zones(dumps(doc))
        assert zs.crs_epsg == 31370
        assert zs.zones[0].polygons[0][0][1] == (150_500.0, 170_000.0)
    crs84 = {"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}}
    assert read_zones(dumps({**geojson_doc(), "crs": crs84})).crs_epsg == 4326


def test_f3548_volumes_intent_and_constraint() -> None:
    vols = json.loads(json.dumps(f3548_volumes()))
    zs = read_zones(dumps(vols))
    assert (zs.source, zs.crs_epsg) == ("f3548", 4326)
    assert [z.id for z in zs.zones] == ["intent/0", "intent/1"]
    a, b = zs.zones
    assert a.restriction == b.restriction == "PROHIBITED"
    assert a.polygons == ((_closed(SQUARE),),)  # the open F3548 ring is closed
    assert (a.lower_m, a.lower_ref, a.upper_m, a.upper_ref) == (90.0, "WGS84", 200.0, "WGS84")
    assert a.windows == (TimeWindow(start=datetime(2025, 6, 1, 10, tzinfo=UTC),
                                    end=datetime(2025, 6, 1, 10, 30, tzinfo=UTC)),)
    assert b.circle is not None and b.circle.center == (4.5, 50.9) and b.circle.radius_m == 300.0
    assert b.windows == (TimeWindow(start=datetime(2025, 6, 1, 10, 20, tzinfo=UTC)),)

    intent = read_zones(json.dumps(f3548_intent()))
    assert [z.id for z in intent.zones] == [f"{INTENT_ID}/0", f"{INTENT_ID}/off_nominal/0"]
    details = read_zones(dumps(f3548_intent()["details"]), "f3548")
    assert [z.id for z in details.zones] == ["intent/0", "intent/off_nominal/0"]
    wrapped = read_zones(dumps({"operational_intent": f3548_intent()}))  # a GET response
    assert wrapped.zones == intent.zones
    extents = f3548.PutOperationalIntentReferenceParameters(
        extents=f3548_volumes(), key=[], state=f3548.OperationalIntentState.Accepted,
        uss_base_url="https://uss1.example.com")
    ImplicitDict.parse(json.loads(json.dumps(extents)), f3548.PutOperationalIntentReferenceParameters)
    assert read_zones(dumps(extents)).zones == zs.zones
    one = read_zones(dumps(vols[0]))
    assert [z.id for z in one.zones] == ["intent/0"] and one.zones[0] == a

    # feet, a closed ring given closed, no times (permanent), no upper altitude (unlimited)
    vol = {"volume": {"outline_polygon": {"vertices": [{"lng": x, "lat": y} for x, y in TRIANGLE]},
                      "altitude_lower": {"value": 1000, "reference": "W84", "units": "FT"}}}
    z = read_zones(dumps([vol])).zones[0]
    assert z.polygons == ((_closed(TRIANGLE),),) and z.windows == ()
    assert z.lower_m == pytest.approx(1000 * FEET) and (z.upper_m, z.upper_ref) == (100_000.0, "WGS84")

    # a constraint with an ED-269 geo zone: its restriction, name and message
    geozone = {"identifier": "EBP42", "country": "BEL", "zone_authority": [], "name": "Prison",
               "type": "COMMON", "restriction": "NO_RESTRICTION", "message": "info only"}
    details_c = f3548.ConstraintDetails(volumes=f3548_volumes()[:1], type="geozone", geozone=geozone)
    ImplicitDict.parse(json.loads(json.dumps(details_c)), f3548.ConstraintDetails)
    c = read_zones(dumps(details_c)).zones[0]
    assert (c.id, c.restriction) == ("constraint/0", "NO_RESTRICTION")
    assert (c.name, c.message) == ("Prison", "info only")


def test_detection_and_explicit_format() -> None:
    assert read_zones(dumps(ed269_doc())).source == "ed269"
    assert read_zones(dumps(geojson_doc())).source == "geojson"
    assert read_zones(dumps(f3548_intent())).source == "f3548"
    assert read_zones(dumps(f3548_intent()["details"])).source == "f3548"
    assert read_zones(dumps(f3548_volumes())).source == "f3548"
    assert read_zones(b"\xef\xbb\xbf" + dumps(geojson_doc())).source == "geojson"  # a UTF-8 BOM
    # ED-269 detected by title + restriction even with a broken geometry member: the ED-269 error, named
    doc = ed269_doc()
    doc["features"][1]["geometry"] = {"type": "Polygon"}
    assert errors(dumps(doc)).field == "features[1].geometry"
    # an explicit format is obeyed: a GeoJSON file read as ED-269 fails on ED-269's fields
    e = errors(dumps(geojson_doc()), "ed269")
    assert e.field == "features[0].identifier"


def test_content_id() -> None:
    a = read_zones(dumps(ed269_doc()), name="a")
    b = read_zones(json.dumps(ed269_doc(), indent=2, sort_keys=True), name="b")
    assert a.zone_set_id == b.zone_set_id and len(a.zone_set_id) == 16
    # the same instant written in another time zone is the same content
    doc = ed269_doc()
    doc["features"][0]["applicability"][0]["startDateTime"] = "2025-03-30T01:00:00+01:00"
    assert read_zones(dumps(doc)).zone_set_id == a.zone_set_id
    doc["features"][0]["geometry"][0]["upperLimit"] = 1400
    assert read_zones(dumps(doc)).zone_set_id != a.zone_set_id
    g = read_zones(dumps(geojson_doc()))
    assert g.zone_set_id != a.zone_set_id
    assert read_zones(dumps(geojson_doc()), name="other").zone_set_id == g.zone_set_id


# ---------------------------------------------------------------------------------------------------
# bad files


def _ed(edit: Callable[[dict[str, Any]], Any]) -> bytes:
    doc = ed269_doc()
    edit(doc)
    return dumps(doc)


def _gj(edit: Callable[[dict[str, Any]], Any]) -> bytes:
    doc = geojson_doc()
    edit(doc)
    return dumps(doc)


def _f3(edit: Callable[[list[dict[str, Any]]], Any]) -> bytes:
    doc = json.loads(json.dumps(f3548_volumes()))
    edit(doc)
    return dumps(doc)


def _set(path: str, value: Any) -> Callable[[Any], None]:
    """An edit that sets the member at ``a.b[0].c`` (dots and [i])."""
    parts = [p for p in path.replace("[", ".").replace("]", "").split(".") if p]

    def edit(doc: Any) -> None:
        node = doc
        for p in parts[:-1]:
            node = node[int(p)] if p.isdigit() else node[p]
        last = parts[-1]
        if last.isdigit():
            node[int(last)] = value
        else:
            node[last] = value

    return edit


def _del(path: str) -> Callable[[Any], None]:
    parts = [p for p in path.replace("[", ".").replace("]", "").split(".") if p]

    def edit(doc: Any) -> None:
        node = doc
        for p in parts[:-1]:
            node = node[int(p)] if p.isdigit() else node[p]
        del node[parts[-1]]

    return edit


def _dup_ids(doc: dict[str, Any]) -> None:
    doc["features"][1]["identifier"] = "EBBR1#2"


BOWTIE = [[4.46, 50.89], [4.47, 50.90], [4.47, 50.89], [4.46, 50.90], [4.46, 50.89]]

BAD: list[tuple[str, Any, str, str]] = [
    # (kind, data, field, part of the reason)
    ("not UTF-8", b'{"type": "Polygon", "name": "\xff\xfe"}', "data", "UTF-8"),
    ("not JSON", b'{"type": "FeatureCollection", "features": [', "data", "JSON"),
    ("empty", b"  \n", "data", "empty"),
    ("NaN", b'{"type": "Point", "coordinates": [NaN, 1]}', "data", "NaN"),
    ("deep nesting", b"[" * 200_000 + b"]" * 200_000, "data", "JSON"),
    ("root a number", b"42", "data", "must be an object"),
    ("not bytes", 42, "data", "bytes or str"),
    ("geojson type", dumps({"type": "GeometryCollection", "geometries": []}), "type", "FeatureCollection"),
    ("no zone", dumps({"type": "FeatureCollection", "features": []}), "features", "empty"),
    ("open ring", _gj(_set("features[0].geometry.coordinates[0]", SQUARE[:-1])),
     "features[0].geometry.coordinates[0]", "closed"),
    ("too few distinct vertices",
     _gj(_set("features[3].geometry.coordinates[0]", [[4.0, 50.0], [4.1, 50.0], [4.0, 50.0], [4.0, 50.0]])),
     "features[3].geometry.coordinates[0]", "3 distinct"),
    ("self-intersection", _gj(_set("features[3].geometry.coordinates", [BOWTIE])),
     "features[3].geometry.coordinates", "Self-intersection"),
    ("hole outside", _gj(_set("features[0].geometry.coordinates[1]", TRIANGLE)),
     "features[0].geometry.coordinates", "not a valid polygon"),
    ("longitude", _gj(_set("features[0].geometry.coordinates[0][1][0]", 184.0)),
     "features[0].geometry.coordinates[0][1]", "longitude"),
    ("latitude", _ed(_set("features[1].geometry[0].horizontalProjection.coordinates[0][2][1]", -91)),
     "features[1].geometry[0].horizontalProjection.coordinates[0][2]", "latitude"),
    ("coordinate a text", _gj(_set("features[3].geometry.coordinates[0][1][0]", "4.49")),
     "features[3].geometry.coordinates[0][1][0]", "number"),
    ("infinite number",
     _gj(_set("features[1].properties.upper_m", 12345.678)).replace(b"12345.678", b"1e400"),
     "features[1].properties.upper_m", "finite"),
    ("huge integer", _gj(_set("features[1].properties.upper_m", 10**400)), "features[1].properties.upper_m",
     "finite"),
    ("boolean number", _gj(_set("features[2].properties.radius_m", True)), "features[2].properties.radius_m",
     "number"),
    ("upper below lower", _gj(_set("features[0].properties.upper_m", -5)),
     "features[0].properties.upper_m", "above the lower"),
    ("limit out of range", _ed(_set("features[0].geometry[0].upperLimit", 400_000)),
     "features[0].geometry[0].upperLimit", "between"),
    ("restriction", _gj(_set("features[0].properties.restriction", "FORBIDDEN")),
     "features[0].properties.restriction", "PROHIBITED"),
    ("reference", _gj(_set("features[1].properties.lower_reference", "MSL")),
     "features[1].properties.lower_reference", "AMSL"),
    ("uom", _ed(_set("features[0].geometry[1].uomDimensions", "NM")), "features[0].geometry[1].uomDimensions",
     "FT"),
    ("ed269 vertical reference", _ed(_del("features[1].geometry[0].lowerVerticalReference")),
     "features[1].geometry[0].lowerVerticalReference", "AGL"),
    ("lowerLimit a text", _ed(_set("features[0].geometry[0].lowerLimit", "GND")),
     "features[0].geometry[0].lowerLimit", "number"),
    ("projection type", _ed(_set("features[0].geometry[0].horizontalProjection.type", "Ellipse")),
     "features[0].geometry[0].horizontalProjection.type", "Circle"),
    ("circle radius", _ed(_set("features[0].geometry[1].horizontalProjection.radius", -3)),
     "features[0].geometry[1].horizontalProjection.radius", "above 0"),
    ("missing identifier", _ed(_del("features[1].identifier")), "features[1].identifier", "missing"),
    ("geometry empty", _ed(_set("features[1].geometry", [])), "features[1].geometry", "empty"),
    ("geometry not a list", _ed(_set("features[1].geometry", "POLYGON")), "features[1].geometry", "list"),
    ("zone id too long", _ed(_set("features[0].identifier", "x" * 127)), "features[0].identifier",
     "longer than 128"),
    ("duplicate ids", _ed(_dup_ids), "features[1].identifier", "twice"),
    ("name too long", _ed(_set("features[1].name", "x" * 300)), "features[1].name", "longer"),
    ("lone surrogate", b'{"type": "Feature", "properties": {"name": "\\ud800"}, "geometry": '
     + dumps({"type": "Polygon", "coordinates": [TRIANGLE]}) + b"}", "properties.name", "Unicode"),
    ("permanent", _ed(_set("features[1].applicability[0].permanent", "MAYBE")),
     "features[1].applicability[0].permanent", "YES"),
    ("time without zone", _ed(_set("features[0].applicability[0].startDateTime", "2025-03-30T00:00:00")),
     "features[0].applicability[0].startDateTime", "time zone"),
    ("date only", _gj(_set("features[0].properties.end", "2025-06-30")), "features[0].properties.end",
     "RFC 3339"),
    ("end before start", _ed(_set("features[0].applicability[0].endDateTime", "2025-01-01T00:00:00Z")),
     "features[0].applicability[0].endDateTime", "after the start"),
    ("bad day", _ed(_set("features[0].applicability[0].schedule[0].day[1]", "FUNDAY")),
     "features[0].applicability[0].schedule[0].day[1]", "MON"),
    ("bad time of day", _ed(_set("features[0].applicability[0].schedule[1].endTime", "25:00")),
     "features[0].applicability[0].schedule[1].endTime", "time of day"),
    ("daily_start alone", _gj(_del("features[0].properties.daily_end")), "features[0].properties.daily_end",
     "together"),
    ("days string", _gj(_set("features[0].properties.days", "SAT,SOMEDAY")), "features[0].properties.days",
     "MON"),
    ("point without radius", _gj(_del("features[2].properties.radius_m")), "features[2].properties.radius_m",
     "missing"),
    ("line string", _gj(_set("features[3].geometry", {"type": "LineString", "coordinates": TRIANGLE})),
     "features[3].geometry.type", "Polygon"),
    ("properties not an object", _gj(_set("features[1].properties", [1])), "features[1].properties",
     "object"),
    ("feature not a Feature", _gj(_set("features[2].type", "Feat")), "features[2].type", "Feature"),
    ("geographic crs", _gj(_set("crs", {"type": "name", "properties": {"name": "EPSG:4258"}})), "crs",
     "projected"),
    ("unknown crs", _gj(_set("crs", {"type": "name", "properties": {"name": "EPSG:999999"}})), "crs",
     "not a known CRS"),
    ("crs not EPSG", _gj(_set("crs", {"type": "name", "properties": {"name": "+proj=longlat"}})),
     "crs.properties.name", "EPSG"),
    ("two crs", _gj(_set("features[1].crs", {"type": "name", "properties": {"name": "EPSG:31370"}})),
     "features[1].crs", "one CRS"),
    ("f3548 no outline", _f3(_del("[0].volume.outline_polygon")), "volumes[0].volume", "exactly one"),
    ("f3548 two outlines", _f3(_set("[0].volume.outline_circle", {"center": {"lng": 4.5, "lat": 50.9},
                                                                   "radius": {"value": 9, "units": "M"}})),
     "volumes[0].volume", "exactly one"),
    ("f3548 altitude reference", _f3(_set("[1].volume.altitude_lower.reference", "SFC")),
     "volumes[1].volume.altitude_lower.reference", "W84"),
    ("f3548 altitude units", _f3(_set("[1].volume.altitude_upper.units", "KM")),
     "volumes[1].volume.altitude_upper.units", "FT"),
    ("f3548 vertex", _f3(_set("[0].volume.outline_polygon.vertices[1].lat", 95.0)),
     "volumes[0].volume.outline_polygon.vertices[1]", "latitude"),
    ("f3548 vertex missing", _f3(_del("[0].volume.outline_polygon.vertices[2].lng")),
     "volumes[0].volume.outline_polygon.vertices[2].lng", "missing"),
    ("f3548 two vertices", _f3(_set("[0].volume.outline_polygon.vertices",
                                    [{"lng": 4.0, "lat": 50.0}, {"lng": 4.1, "lat": 50.0}])),
     "volumes[0].volume.outline_polygon.vertices", "3 distinct"),
    ("f3548 time", _f3(_set("[0].time_start.value", "yesterday")), "volumes[0].time_start.value", "RFC 3339"),
    ("f3548 time format", _f3(_set("[0].time_start.format", "UNIX")), "volumes[0].time_start.format",
     "RFC3339"),
    ("f3548 end before start", _f3(_set("[0].time_end.value", "2025-06-01T09:00:00Z")),
     "volumes[0].time_end.value", "after the start"),
    ("f3548 upper below lower", _f3(_set("[1].volume.altitude_upper.value", 50)),
     "volumes[1].volume.altitude_upper.value", "above the lower"),
    ("f3548 radius", _f3(_set("[1].volume.outline_circle.radius.value", 0)),
     "volumes[1].volume.outline_circle.radius.value", "above 0"),
    ("f3548 reference id", dumps({"reference": {"manager": "x"}, "details": {"volumes": []}}), "reference.id",
     "missing"),
    ("f3548 no volumes", dumps({"volumes": []}), "data", "no zone"),
    ("f3548 object without volumes", dumps({"details": {"priority": 3}}), "details", "no 'volumes'"),
]


@pytest.mark.parametrize(("kind", "data", "field", "reason"), BAD, ids=[b[0] for b in BAD])
def test_bad_files_name_the_field(kind: str, data: Any, field: str, reason: str) -> None:
    e = errors(data)
    assert type(e) is InvalidInput
    assert e.field == field, (kind, e.problems)
    assert reason in e.reason, (kind, e.reason)
    assert e.problems[0] == (e.field, e.problems[0][1])


def test_at_least_twenty_kinds_of_bad_files() -> None:
    assert len({b[0] for b in BAD}) >= 20


def test_every_problem_of_a_file_at_once() -> None:
    doc = ed269_doc()
    doc["features"][0]["restriction"] = "NOPE"
    doc["features"][0]["geometry"][0]["lowerLimit"] = "GND"
    doc["features"][0]["geometry"][1]["horizontalProjection"]["center"] = [200, 50]
    doc["features"][1]["applicability"][0]["permanent"] = None
    doc["features"][1]["geometry"][0]["upperLimit"] = -1
    e = errors(dumps(doc))
    fields = [f for f, _ in e.problems]
    assert fields == [
        "features[0].restriction",
        "features[0].geometry[0].lowerLimit",
        "features[0].geometry[1].horizontalProjection.center",
        "features[1].applicability[0].permanent",
        "features[1].geometry[0].upperLimit",
    ]
    assert e.field == "features[0].restriction" and "4 more problem" in e.reason
    assert str(e).startswith("features[0].restriction: ")

    vols = json.loads(json.dumps(f3548_volumes()))
    vols[0]["time_end"]["value"] = "2025-06-01T09:00:00Z"
    vols[1]["volume"]["altitude_lower"]["reference"] = "AGL"
    vols.append({"volume": {"outline_polygon": {"vertices": []}}, "time_end": {"value": "soon"}})
    e = errors(dumps({"volumes": vols, "priority": 0}))
    assert [f for f, _ in e.problems] == [
        "volumes[0].time_end.value",
        "volumes[1].volume.altitude_lower.reference",
        "volumes[2].volume.outline_polygon.vertices",
        "volumes[2].time_end.value",
    ]


def test_size_limits() -> None:
    with pytest.raises(InputTooLarge) as info:
        read_zones(b" " * (MAX_BYTES + 1))
    assert info.value.field == "data"
    with pytest.raises(InputTooLarge):
        read_zones(" " * (MAX_BYTES + 1))
    feature = {"type": "Feature", "properties": {},
               "geometry": {"type": "Polygon", "coordinates": [TRIANGLE]}}
    with pytest.raises(InputTooLarge) as info:
        read_zones(dumps({"type": "FeatureCollection", "features": [feature] * (MAX_ZONES + 1)}))
    assert info.value.field == "features"
    ring = [[4.0 + i * 1e-6, 50.0] for i in range(MAX_VERTICES)] + [[4.0, 50.1], [4.0, 50.0]]
    with pytest.raises(InputTooLarge) as info:
        read_zones(dumps({"type": "Polygon", "coordinates": [ring]}))
    assert info.value.field == "coordinates[0]"
    vol = {"volume": {"outline_polygon": {"vertices": [{"lng": 4.0 + i * 1e-6, "lat": 50.0}
                                                       for i in range(MAX_VERTICES // 2 - 1)]}}}
    with pytest.raises(InputTooLarge) as info:
        read_zones(dumps([vol, vol, vol]))
    assert info.value.field == "volumes[2].volume.outline_polygon.vertices"


def test_arguments() -> None:
    assert errors(dumps(geojson_doc()), "kml").field == "format"
    with pytest.raises(InvalidInput) as info:
        read_zones(dumps(geojson_doc()), name="")
    assert info.value.field == "name"


# ---------------------------------------------------------------------------------------------------
# robustness: every member of the good documents replaced by junk gives a ZoneSet or an InvalidInput


JUNK: tuple[Any, ...] = (None, "x", -1e9, 1e9, [], {}, True, [[1]], 0)


def _paths(node: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    if path:
        yield path
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:3]):
            yield from _paths(v, (*path, i))


@pytest.mark.parametrize("make", [ed269_doc, geojson_doc, lambda: json.loads(json.dumps(f3548_intent()))],
                         ids=["ed269", "geojson", "f3548"])
def test_junk_anywhere_is_invalid_input_or_a_zone_set(make: Callable[[], Any]) -> None:
    base = make()
    n = 0
    for path in _paths(base):
        for junk in JUNK:
            doc = copy.deepcopy(base)
            node = doc
            for p in path[:-1]:
                node = node[p]
            node[path[-1]] = junk
            try:
                read_zones(dumps(doc))
            except InvalidInput as exc:
                assert exc.problems and all(isinstance(r, str) and r for _, r in exc.problems)
                assert not any("cannot be read as" in r for _, r in exc.problems), (path, junk, exc.problems)
                assert all(f is not None for f, _ in exc.problems)
            n += 1
    assert n > 300
