"""The earth's field where and when a log was recorded, from the World
Magnetic Model (`pygeomag`, NOAA/BGS coefficients WMM2010 to WMM2025, each
valid five years from its epoch).

The expected field strength and inclination are shown beside the measured
ones (a large difference means a disturbed site, e.g. indoors, or a wrong
scale), and can be the field-strength gauge (``--field-strength model``).
"""
from __future__ import annotations

import datetime as _dt
from typing import Optional, Union

DateLike = Union[float, str, _dt.date, _dt.datetime]

_EPOCHS = (2010, 2015, 2020, 2025)


def decimal_year(when: DateLike) -> float:
    """A date as a decimal year: a number (2024.5), an ISO date or time
    ("2024-07-01", "2024-07-01T12:00:00"), a date or datetime (UTC)."""
    if isinstance(when, (int, float)):
        return float(when)
    if isinstance(when, str):
        try:
            when = _dt.datetime.fromisoformat(when.strip())
        except ValueError as e:
            raise ValueError(f"date {when!r}: expected YYYY-MM-DD or a decimal year") from e
    if isinstance(when, _dt.datetime):
        d = when.replace(tzinfo=None) if when.tzinfo is None else when.astimezone(_dt.timezone.utc).replace(tzinfo=None)
    elif isinstance(when, _dt.date):
        d = _dt.datetime(when.year, when.month, when.day)
    else:
        raise TypeError(f"date: expected a number, string, date or datetime (got {type(when).__name__})")
    start = _dt.datetime(d.year, 1, 1)
    return d.year + (d - start).total_seconds() / (_dt.datetime(d.year + 1, 1, 1) - start).total_seconds()


def parse_location(text: str) -> tuple:
    """"LAT,LON[,ALT]" (degrees, degrees, metres above mean sea level)."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError as e:
        raise ValueError(f"location {text!r}: expected LAT,LON[,ALT] in degrees and metres") from e
    if len(vals) not in (2, 3) or not (-90 <= vals[0] <= 90 and -180 <= vals[1] <= 360):
        raise ValueError(f"location {text!r}: expected LAT,LON[,ALT] with -90 <= LAT <= 90, -180 <= LON <= 360")
    return vals[0], vals[1], vals[2] if len(vals) == 3 else 0.0


def expected_field(lat: float, lon: float, alt_m: float = 0.0, date: Optional[DateLike] = None) -> dict:
    """The model's field at a place and date (default: today, UTC):
    ``field_strength`` (µT), ``inclination`` (°, down positive),
    ``declination`` (°, east positive), ``model`` ("WMM2025"...), ``date``
    (decimal year). The altitude is taken as above the ellipsoid (the
    model's input; the geoid differs by < 110 m, ~0.002 µT)."""
    from pygeomag import GeoMag

    year = decimal_year(date if date is not None else _dt.datetime.now(_dt.timezone.utc))
    epoch = max((e for e in _EPOCHS if e <= year), default=None)
    if epoch is None or year >= _EPOCHS[-1] + 5:
        raise ValueError(f"date {year:.2f}: the World Magnetic Model covers {_EPOCHS[0]}.0 to {_EPOCHS[-1] + 5}.0")
    r = GeoMag(base_year=epoch).calculate(glat=float(lat), glon=float(lon), alt=float(alt_m) / 1000.0, time=year)
    return {"field_strength": r.f / 1000.0, "inclination": r.i, "declination": r.d, "model": f"WMM{epoch}",
            "date": year, "lat": float(lat), "lon": float(lon), "alt_m": float(alt_m)}
