"""numpy record tables <-> sensor_msgs/PointCloud2, sim-time stamps and /clock.

The per-epoch bulk tables (satellites, ground_stations, edges,
metrics/windows, metrics/accumulation) are stamped, typed record tables
carried in a ``sensor_msgs/PointCloud2`` (one point = one row; ``height =
1``); the topics schedulers read are satqnet_interfaces messages
(:mod:`satqnet_ros.typed_messages`, which uses the ``WAITS_DTYPE``,
``FORECAST_DTYPE`` and ``metrics_dtype`` tables below as its numpy side).
The field list is the table's schema:
:func:`to_cloud` derives ``fields``/``point_step`` from a numpy structured
dtype and copies the rows in one block; :func:`from_cloud` rebuilds the dtype
from the fields, checks it against the expected one and returns a zero-copy
view of ``msg.data``. No per-row Python loop either way.

The ``*_DTYPE`` constants below are the topic contract (README "Topic
contract"). Criteria are coded as :data:`CRITERION_CODE`; ECEF coordinates
are metres in the ``earth`` frame (REP 105). The ``satellites`` and
``ground_stations`` tables carry each position twice: ``x, y, z`` float32,
the fields RViz's ``xyz_pc_transformer`` needs to render the cloud, and
``x64, y64, z64`` float64, the exact values the pipeline uses (float32
resolves only about 0.5 m at the Earth's radius); write them with
:func:`set_ecef_m`, read them with :func:`ecef_m`.

Sim time: epoch k is stamped ``t_start + k*dt`` (UTC, as
``builtin_interfaces/Time``); :class:`SimTime` converts both ways in integer
nanoseconds, so the mapping is exact.
"""

import array
import calendar
import math

import numpy as np
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField

from satqnet_core.earth import parse_utc

__all__ = [
    "FRAME_ID",
    "CRITERIA",
    "CRITERION_CODE",
    "SATELLITE_DTYPE",
    "STATION_DTYPE",
    "EDGE_DTYPE",
    "WINDOW_DTYPE",
    "ACCUMULATION_DTYPE",
    "WAITS_DTYPE",
    "FORECAST_DTYPE",
    "MessageError",
    "set_ecef_m",
    "ecef_m",
    "metrics_dtype",
    "threshold_tag",
    "up_field_name",
    "to_cloud",
    "from_cloud",
    "cloud_fields",
    "SimTime",
]

FRAME_ID = "earth"  # ECEF (REP 105 frame "earth"): x to (0 N, 0 E), z to the north pole

CRITERIA = ("city", "lcc")
CRITERION_CODE = {name: i for i, name in enumerate(CRITERIA)}

# x, y, z first and float32: RViz renders a PointCloud2 only with FLOAT32 x/y/z
_XYZ = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
_XYZ64 = [("x64", "<f8"), ("y64", "<f8"), ("z64", "<f8")]
SATELLITE_DTYPE = np.dtype(_XYZ + [("shell", "<u4")] + _XYZ64 + [("plane", "<u4"), ("slot", "<u4")])
STATION_DTYPE = np.dtype(_XYZ + [("id", "<u4")] + _XYZ64 + [("lat_deg", "<f8"), ("lon_deg", "<f8"),
                                                            ("n_cities", "<u4")])
EDGE_DTYPE = np.dtype([("station_a", "<u4"), ("station_b", "<u4"), ("satellite", "<u4"),
                       ("rate_hz", "<f8")])
WINDOW_DTYPE = np.dtype([("window_s", "<f8"), ("k", "<u4"), ("city_frac", "<f8"), ("lcc_frac", "<f8"),
                         ("city_pairs", "<u4"), ("lcc_size", "<u4")])
ACCUMULATION_DTYPE = np.dtype([("criterion", "u1"), ("threshold", "<f8"), ("k", "<u4"),
                               ("accumulation_epochs", "<i4"), ("accumulation_s", "<f8")])
WAITS_DTYPE = np.dtype([("criterion", "u1"), ("threshold", "<f8"), ("window_s", "<f8"), ("k", "<u4"),
                        ("up", "u1"), ("open_down_s", "<f8"), ("last_down_s", "<f8"),
                        ("mean_wait_s", "<f8"), ("n_down_runs", "<u4"), ("up_fraction", "<f8")])
FORECAST_DTYPE = np.dtype([("criterion", "u1"), ("threshold", "<f8"), ("k", "<u4"),
                           ("wait_s", "<f8"), ("lookahead_s", "<f8")])

_METRICS_BASE = [("k", "<u4"), ("t_s", "<f8"), ("lcc_frac", "<f8"), ("city_frac", "<f8"),
                 ("S", "<f8"), ("E", "<f8"), ("n_edges", "<u4"), ("city_pairs", "<u4"),
                 ("lcc_size", "<u4"), ("held", "u1")]

# PointField datatype codes (sensor_msgs/PointField constants) by numpy dtype.
_NP_TO_FIELD = {
    np.dtype("i1"): PointField.INT8, np.dtype("u1"): PointField.UINT8,
    np.dtype("<i2"): PointField.INT16, np.dtype("<u2"): PointField.UINT16,
    np.dtype("<i4"): PointField.INT32, np.dtype("<u4"): PointField.UINT32,
    np.dtype("<f4"): PointField.FLOAT32, np.dtype("<f8"): PointField.FLOAT64,
}
_FIELD_TO_NP = {v: k for k, v in _NP_TO_FIELD.items()}


class MessageError(ValueError):
    """A message that does not match the table it should carry."""


def set_ecef_m(table, pos_m):
    """Write (n, 3) ECEF positions (m) into a ``satellites``/``ground_stations`` table.

    The float64 values go to ``x64, y64, z64`` unchanged, their float32
    roundings to ``x, y, z``.
    """
    for i, axis in enumerate("xyz"):
        table[axis + "64"] = pos_m[:, i]
        table[axis] = pos_m[:, i]
    return table


def ecef_m(rows, out=None):
    """(n, 3) float64 ECEF positions (m) of a ``satellites``/``ground_stations`` table."""
    if out is None:
        out = np.empty((rows.shape[0], 3), np.float64)
    for i, axis in enumerate("xyz"):
        out[:, i] = rows[axis + "64"]
    return out


def threshold_tag(theta):
    """Short name of a threshold: 0.5 -> "050", 1.0 -> "100", 0.555 -> "0p555"."""
    pct = theta * 100.0
    if abs(pct - round(pct)) < 1e-9:
        return f"{int(round(pct)):03d}"
    return f"{theta:.6g}".replace(".", "p")


def up_field_name(criterion, theta):
    """Field of the metrics table holding U_k at W = dt, e.g. ``up_city_050``."""
    return f"up_{criterion}_{threshold_tag(theta)}"


def metrics_dtype(thresholds, criteria=CRITERIA):
    """Dtype of the one-row ``metrics`` table for a threshold set.

    Parameters
    ----------
    thresholds : sequence of float
        theta values (analysis.thresholds).
    criteria : sequence of str
        Criteria present (analysis.criteria).
    """
    fields = list(_METRICS_BASE)
    for crit in criteria:
        for theta in thresholds:
            fields.append((up_field_name(crit, float(theta)), "u1"))
    return np.dtype(fields)


def cloud_fields(dtype):
    """``PointField`` list of a packed structured dtype (offsets from the dtype)."""
    out = []
    for name in dtype.names:
        sub, offset = dtype.fields[name][:2]
        if sub not in _NP_TO_FIELD:
            raise MessageError(f"field {name!r}: dtype {sub} has no PointField type")
        out.append(PointField(name=name, offset=int(offset), datatype=_NP_TO_FIELD[sub], count=1))
    return out


def to_cloud(table, stamp, frame_id=FRAME_ID):
    """Pack a structured array into a ``PointCloud2`` (one point per row).

    Parameters
    ----------
    table : numpy structured array, shape (n,)
        Rows; fields of the types in ``_NP_TO_FIELD``. n = 0 is allowed.
    stamp : builtin_interfaces/Time
        Header stamp (the epoch's sim time).
    frame_id : str

    Returns
    -------
    sensor_msgs/PointCloud2
        ``height = 1``, ``width = n``, little-endian, dense.

    Notes
    -----
    O(n) bytes copied once into ``array.array('B')``, which the generated
    message setter stores without a per-element check.
    """
    table = np.ascontiguousarray(table)
    if table.dtype.names is None or table.ndim != 1:
        raise MessageError("to_cloud needs a 1-D structured array")
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height = 1
    msg.width = int(table.shape[0])
    msg.fields = cloud_fields(table.dtype)
    msg.is_bigendian = False
    msg.point_step = int(table.dtype.itemsize)
    msg.row_step = msg.point_step * msg.width
    msg.is_dense = True
    data = array.array("B")
    data.frombytes(table.tobytes())
    msg.data = data
    return msg


_DTYPE_CACHE = {}  # (fields, point_step, is_bigendian) -> dtype: every epoch's message has the same layout


def _dtype_of(msg):
    key = (tuple((f.name, f.offset, f.datatype, f.count) for f in msg.fields), int(msg.point_step),
           bool(msg.is_bigendian))
    dtype = _DTYPE_CACHE.get(key)
    if dtype is None:
        dtype = _make_dtype(msg)
        if len(_DTYPE_CACHE) < 256:  # a handful of layouts in a run; a stream of odd ones is not kept
            _DTYPE_CACHE[key] = dtype
    return dtype


def _make_dtype(msg):
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype not in _FIELD_TO_NP:
            raise MessageError(f"field {f.name!r}: unknown PointField datatype {f.datatype}")
        if f.count != 1:
            raise MessageError(f"field {f.name!r}: count {f.count} (only scalar fields are used)")
        np_type = _FIELD_TO_NP[f.datatype]
        names.append(f.name)
        formats.append(np_type.newbyteorder(">") if msg.is_bigendian else np_type)
        offsets.append(f.offset)
    try:
        return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                         "itemsize": int(msg.point_step)})
    except (ValueError, TypeError) as exc:
        raise MessageError(f"inconsistent fields/point_step: {exc}") from None


def _describe(dtype):
    return ", ".join(f"{n}:{dtype.fields[n][0].str}" for n in dtype.names)


def from_cloud(msg, expected=None):
    """Rows of a ``PointCloud2`` as a structured array (a view of ``msg.data``).

    Parameters
    ----------
    msg : sensor_msgs/PointCloud2
    expected : numpy dtype, optional
        The table's schema; the message must carry exactly these field names
        in this order with these types (offsets may differ, e.g. padding).

    Returns
    -------
    numpy structured array, shape (width*height,)
        Read-only when it views the message buffer.

    Raises
    ------
    MessageError
        Fields do not match ``expected``, or the data size does not match
        ``width*height*point_step``.
    """
    dtype = _dtype_of(msg)
    n = int(msg.width) * int(msg.height)
    if expected is not None:
        if dtype.names != expected.names or any(
                dtype.fields[k][0].newbyteorder("=") != expected.fields[k][0].newbyteorder("=")
                for k in expected.names):
            raise MessageError(f"fields [{_describe(dtype)}] do not match the expected [{_describe(expected)}]")
    if len(msg.data) != n * dtype.itemsize:
        raise MessageError(f"data holds {len(msg.data)} bytes; width*height*point_step = {n * dtype.itemsize}")
    if n == 0:
        return np.zeros(0, dtype if expected is None else expected)
    rows = np.frombuffer(msg.data, dtype=dtype, count=n)
    if expected is not None and dtype != expected:
        # other offsets or byte order: repack to the canonical layout
        out = np.empty(n, expected)
        for name in expected.names:
            out[name] = rows[name]
        return out
    return rows


class SimTime:
    """Exact map between epoch index k and its sim-time stamp t_start + k*dt.

    Parameters
    ----------
    start_utc : str
        ISO 8601 UTC instant (``time.start_utc``).
    step_s : float
        dt, s.
    """

    def __init__(self, start_utc, step_s):
        start = parse_utc(start_utc)
        self.t0_ns = calendar.timegm(start.utctimetuple()) * 10**9 + start.microsecond * 1000
        self.step_ns = int(round(float(step_s) * 1e9))
        if self.step_ns <= 0:
            raise ValueError("step_s must be at least 1 ns")
        self.step_s = float(step_s)

    @classmethod
    def from_config(cls, cfg):
        return cls(cfg["time"]["start_utc"], cfg["time"]["step_s"])

    def ns(self, k):
        """Sim time of epoch k in integer nanoseconds since the Unix epoch."""
        return self.t0_ns + int(k) * self.step_ns

    def stamp(self, k):
        """``builtin_interfaces/Time`` of epoch k."""
        sec, nsec = divmod(self.ns(k), 10**9)
        return Time(sec=int(sec), nanosec=int(nsec))

    def clock(self, k):
        """``rosgraph_msgs/Clock`` of epoch k."""
        return Clock(clock=self.stamp(k))

    def epoch(self, stamp):
        """Epoch index of a stamp; raises :class:`MessageError` off the epoch grid.

        A stamp within a quarter step of an epoch is accepted (clock sources
        that round to microseconds still land on their epoch).
        """
        ns = int(stamp.sec) * 10**9 + int(stamp.nanosec) - self.t0_ns
        k = int(math.floor(ns / self.step_ns + 0.5))
        if abs(ns - k * self.step_ns) > self.step_ns // 4:
            raise MessageError(f"stamp {stamp.sec}.{stamp.nanosec:09d} is not on the epoch grid "
                               f"(t_start + k*{self.step_s:g} s)")
        return k
