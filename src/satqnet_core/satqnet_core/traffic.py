"""Traffic-matrix cities and their ground stations (MODEL.md section 4).

The traffic matrix is a plain CSV file (UTF-8, header row, no comment lines)
with the columns ``name,country,lat,lon,group``: one city per row, ``country``
an ISO 3166-1 alpha-2 code, ``lat``/``lon`` geocentric degrees, ``group``
``financial`` or ``population``. The shipped ``config/traffic_matrix.csv``
lists the top 100 centres of the Global Financial Centres Index (GFCI 38,
September 2025) plus 20 population hubs; see ``tests/test_traffic.py`` for
sources and checks.

Each city maps to its nearest ground station by great-circle distance.
"""

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import schema
from .config import read_text
from .earth import great_circle_distance_m
from .errors import ConfigError

__all__ = ["CITY_COLUMNS", "CITY_GROUPS", "Cities", "load_cities", "map_cities_to_stations"]

CITY_COLUMNS = ("name", "country", "lat", "lon", "group")
CITY_GROUPS = ("financial", "population")

_KEY = "traffic.cities"
_COLUMNS_TEXT = "columns " + ",".join(CITY_COLUMNS)
_MAX_TEXT = 200  # characters of a name or country code
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")  # NUL, tabs, line breaks, ...


@dataclass
class Cities:
    """Traffic-matrix cities (MODEL.md section 4).

    Attributes
    ----------
    name : numpy.ndarray of str, shape (n,)
        Unique city names, in file order (the city index).
    country : numpy.ndarray of str, shape (n,)
        Country codes as given (ISO 3166-1 alpha-2 in the shipped file).
    lat_deg : numpy.ndarray of float64, shape (n,)
        Latitude in [-90, 90], degrees.
    lon_deg : numpy.ndarray of float64, shape (n,)
        Longitude in [-180, 180), degrees.
    group : numpy.ndarray of str, shape (n,)
        ``"financial"`` or ``"population"``.
    """

    name: np.ndarray
    country: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    group: np.ndarray

    @property
    def n(self):
        """Number of cities."""
        return int(self.lat_deg.shape[0])


def _coordinate(key, text, column):
    f = schema.field(f"city.{column}")
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(key, text, f.allowed) from None
    if value != value or abs(value) == float("inf"):
        raise ConfigError(key, text, f.allowed)  # the cell as written: "nan", "1e999"
    return f.check(value, key)


def _text(key, text, what):
    allowed = f"a non-empty {what} of at most {_MAX_TEXT} characters, without control characters"
    if not text or len(text) > _MAX_TEXT or _CONTROL.search(text):
        raise ConfigError(key, text, allowed)
    return text


def load_cities(path):
    """Read a traffic-matrix CSV file (MODEL.md section 4).

    Parameters
    ----------
    path : str or os.PathLike
        CSV file with a header row naming at least the columns
        ``name,country,lat,lon,group`` (extra columns are ignored; blank
        lines are skipped).

    Returns
    -------
    Cities
        The cities in file order. A longitude of exactly 180 is stored as -180.

    Raises
    ------
    ConfigError
        Key ``traffic.cities`` for a missing or empty file or a missing column
        (value = the column name); ``traffic.cities[row R].<column>`` for a
        bad cell, where R is the line number in the file (the header is row 1,
        as in a spreadsheet): an empty name or country, a latitude outside
        [-90, 90] or not a number, a longitude outside [-180, 180], an unknown
        group, or a name already used on an earlier row.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(_KEY, str(path), f"an existing CSV file with {_COLUMNS_TEXT}")
    reader = csv.reader(io.StringIO(read_text(path, _KEY), newline=""))
    try:
        cities = _read_rows(reader, path)
    except csv.Error as exc:
        raise ConfigError(f"{_KEY}[row {reader.line_num}]", str(path), f"a well-formed CSV row (csv: {exc})") from None
    names, countries, lats, lons, groups = cities
    if not names:
        raise ConfigError(_KEY, str(path), f"a CSV file with a header row ({_COLUMNS_TEXT}) and at least one city")
    return Cities(
        name=np.array(names, dtype=str),
        country=np.array(countries, dtype=str),
        lat_deg=np.array(lats, dtype=np.float64),
        lon_deg=np.array(lons, dtype=np.float64),
        group=np.array(groups, dtype=str),
    )


def _read_rows(reader, path):
    """Columns of the cities of a CSV reader (header first), checked cell by cell."""
    header = next(reader, None)
    while header is not None and not any(cell.strip() for cell in header):
        header = next(reader, None)
    if header is None:
        raise ConfigError(_KEY, str(path), f"a CSV file with a header row ({_COLUMNS_TEXT}) and at least one city")
    header = [cell.strip() for cell in header]
    for column in CITY_COLUMNS:
        if column not in header:
            raise ConfigError(_KEY, column, _COLUMNS_TEXT)
    col = {column: header.index(column) for column in CITY_COLUMNS}
    names, countries, lats, lons, groups = [], [], [], [], []
    first_row = {}
    for cells in reader:
        if not any(cell.strip() for cell in cells):
            continue
        row = reader.line_num
        key = f"{_KEY}[row {row}]"
        short = [column for column in CITY_COLUMNS if col[column] >= len(cells)]
        if short:
            raise ConfigError(f"{key}.{short[0]}", None, f"a value in each of the {_COLUMNS_TEXT}")
        name = _text(f"{key}.name", cells[col["name"]].strip(), "name")
        country = _text(f"{key}.country", cells[col["country"]].strip(), "country code")
        if name in first_row:
            raise ConfigError(f"{key}.name", name, f"a unique name (already used on row {first_row[name]})")
        lat = _coordinate(f"{key}.lat", cells[col["lat"]].strip(), "lat")
        lon = _coordinate(f"{key}.lon", cells[col["lon"]].strip(), "lon")
        group = cells[col["group"]].strip()
        if group not in CITY_GROUPS:
            raise ConfigError(f"{key}.group", group, " | ".join(CITY_GROUPS))
        first_row[name] = row
        names.append(name)
        countries.append(country)
        lats.append(lat)
        lons.append(-180.0 if lon == 180.0 else lon)
        groups.append(group)
    return names, countries, lats, lons, groups


def map_cities_to_stations(cities, stations):
    """Index of each city's nearest ground station (MODEL.md section 4).

    Parameters
    ----------
    cities : Cities
        Anything with ``lat_deg`` and ``lon_deg`` arrays, degrees.
    stations : satqnet_core.ground.StationSet
        Anything with ``lat_deg`` and ``lon_deg`` arrays, degrees.

    Returns
    -------
    numpy.ndarray of int32, shape (n_cities,)
        Station index at the smallest great-circle (haversine) distance; ties
        go to the lowest station index.

    Raises
    ------
    ValueError
        If there are no stations.

    Notes
    -----
    Dense: O(n_cities * n_stations) time, computed in row blocks so memory
    stays O(block * n_stations).
    """
    c_lat = np.asarray(cities.lat_deg, dtype=np.float64)
    c_lon = np.asarray(cities.lon_deg, dtype=np.float64)
    s_lat = np.asarray(stations.lat_deg, dtype=np.float64)
    s_lon = np.asarray(stations.lon_deg, dtype=np.float64)
    if s_lat.size == 0:
        raise ValueError("no ground stations to map cities to")
    out = np.empty(c_lat.shape[0], dtype=np.int32)
    block = max(1, 4_000_000 // s_lat.size)
    for start in range(0, c_lat.shape[0], block):
        sl = slice(start, start + block)
        d = great_circle_distance_m(c_lat[sl, None], c_lon[sl, None], s_lat[None, :], s_lon[None, :])
        # argmin returns the first minimum: the lowest station index on ties.
        out[sl] = np.argmin(d, axis=1)
    return out
