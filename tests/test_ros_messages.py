"""numpy record tables <-> PointCloud2 and the sim-time stamps (satqnet_ros.messages).

No ROS graph: only the generated message classes are needed.
"""

import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy")
REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from builtin_interfaces.msg import Time  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402

from satqnet_ros import messages as m  # noqa: E402

TABLES = [m.SATELLITE_DTYPE, m.STATION_DTYPE, m.EDGE_DTYPE, m.WINDOW_DTYPE, m.ACCUMULATION_DTYPE,
          m.WAITS_DTYPE, m.FORECAST_DTYPE, m.metrics_dtype([0.5, 0.75, 1.0])]


def _random_table(dtype, n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.zeros(n, dtype)
    for name in dtype.names:
        kind = dtype.fields[name][0]
        if kind.kind == "f":
            t[name] = rng.normal(scale=7e6, size=n)  # ECEF-sized values: float64 must survive exactly
        else:
            info = np.iinfo(kind)
            t[name] = rng.integers(info.min, info.max, size=n, endpoint=True, dtype=kind)
    return t


@pytest.mark.parametrize("dtype", TABLES, ids=lambda d: ",".join(d.names[:3]))
@pytest.mark.parametrize("n", [0, 1, 200_000])
def test_round_trip_is_exact(dtype, n):
    table = _random_table(dtype, n)
    stamp = Time(sec=1767225600, nanosec=5)
    msg = m.to_cloud(table, stamp)
    assert (msg.height, msg.width, msg.point_step) == (1, n, dtype.itemsize)
    assert msg.header.frame_id == "earth" and msg.header.stamp == stamp
    assert [f.name for f in msg.fields] == list(dtype.names)
    assert [f.offset for f in msg.fields] == [dtype.fields[k][1] for k in dtype.names]
    back = m.from_cloud(msg, dtype)
    assert back.dtype == dtype and back.shape == (n,)
    assert back.tobytes() == table.tobytes()  # bit-exact, float64 included


def test_float64_ecef_keeps_millimetres():
    # float32 would round 6 371 000.001 m to the nearest 0.5 m
    t = np.zeros(1, m.SATELLITE_DTYPE)
    t["x"] = 6_371_000.001
    back = m.from_cloud(m.to_cloud(t, Time()), m.SATELLITE_DTYPE)
    assert back["x"][0] == 6_371_000.001


def test_field_datatypes_follow_point_field_codes():
    msg = m.to_cloud(np.zeros(3, m.EDGE_DTYPE), Time())
    assert [f.datatype for f in msg.fields] == [PointField.UINT32] * 3 + [PointField.FLOAT64]
    assert all(f.count == 1 for f in msg.fields)


def test_decoding_without_an_expected_dtype_rebuilds_it():
    t = _random_table(m.WAITS_DTYPE, 10)
    back = m.from_cloud(m.to_cloud(t, Time()))
    assert back.dtype.names == m.WAITS_DTYPE.names
    assert back.tobytes() == t.tobytes()


def test_other_offsets_are_repacked():
    # a producer that pads each field to 8 bytes is still read correctly
    padded = np.dtype({"names": list(m.EDGE_DTYPE.names), "formats": ["<u4", "<u4", "<u4", "<f8"],
                       "offsets": [0, 8, 16, 24], "itemsize": 32})
    t = np.zeros(5, padded)
    t["station_a"] = np.arange(5)
    t["rate_hz"] = np.linspace(1.0, 2.0, 5)
    msg = m.to_cloud(t, Time())
    back = m.from_cloud(msg, m.EDGE_DTYPE)
    assert back.dtype == m.EDGE_DTYPE
    np.testing.assert_array_equal(back["station_a"], np.arange(5))
    np.testing.assert_array_equal(back["rate_hz"], np.linspace(1.0, 2.0, 5))


def test_big_endian_messages_are_read():
    t = _random_table(m.FORECAST_DTYPE, 4)
    msg = m.to_cloud(t, Time())
    big = t.astype(m.FORECAST_DTYPE.newbyteorder(">"))
    msg.is_bigendian = True
    msg.data = np.frombuffer(big.tobytes(), np.uint8).tolist()
    back = m.from_cloud(msg, m.FORECAST_DTYPE)
    assert back.tobytes() == t.tobytes()


@pytest.mark.parametrize("mutate, match", [
    (lambda msg: msg.fields.pop(), "do not match"),
    (lambda msg: setattr(msg.fields[0], "name", "wrong"), "do not match"),
    (lambda msg: setattr(msg.fields[3], "datatype", PointField.FLOAT32), "do not match"),
    (lambda msg: setattr(msg.fields[3], "datatype", 99), "unknown PointField datatype"),
    (lambda msg: setattr(msg, "width", msg.width + 1), "bytes"),
    (lambda msg: setattr(msg.fields[1], "count", 3), "count"),
])
def test_malformed_messages_raise_a_clear_error(mutate, match):
    msg = m.to_cloud(np.zeros(3, m.EDGE_DTYPE), Time())
    mutate(msg)
    with pytest.raises(m.MessageError, match=match):
        m.from_cloud(msg, m.EDGE_DTYPE)


def test_foreign_point_cloud_is_rejected():
    # an ordinary xyz float32 cloud on an edges topic
    msg = PointCloud2(height=1, width=1, point_step=12, row_step=12)
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, n in enumerate("xyz")]
    msg.data = [0] * 12
    with pytest.raises(m.MessageError, match="station_a"):
        m.from_cloud(msg, m.EDGE_DTYPE)


def test_metrics_fields_name_each_criterion_and_threshold():
    names = m.metrics_dtype([0.5, 0.555, 1.0], ["city", "lcc"]).names
    assert {"up_city_050", "up_city_0p555", "up_city_100", "up_lcc_050", "up_lcc_100"} <= set(names)
    assert names[:3] == ("k", "t_s", "lcc_frac")


def test_sim_time_maps_epochs_exactly():
    sim = m.SimTime("2026-01-01T00:00:00Z", 1.0)
    assert sim.stamp(0) == Time(sec=1767225600, nanosec=0)  # 2026-01-01T00:00:00Z in Unix seconds
    assert sim.stamp(14399) == Time(sec=1767225600 + 14399, nanosec=0)
    assert sim.clock(7).clock == sim.stamp(7)
    for k in (0, 1, 12345, 14399):
        assert sim.epoch(sim.stamp(k)) == k


def test_sim_time_with_a_fractional_step():
    sim = m.SimTime("2026-01-01T00:00:00.250Z", 0.5)
    assert sim.stamp(3) == Time(sec=1767225601, nanosec=750_000_000)
    assert sim.epoch(sim.stamp(3)) == 3
    # a clock rounded to the microsecond still lands on its epoch
    assert sim.epoch(Time(sec=1767225601, nanosec=750_000_400)) == 3


def test_stamps_off_the_epoch_grid_are_refused():
    sim = m.SimTime("2026-01-01T00:00:00Z", 1.0)
    with pytest.raises(m.MessageError, match="epoch grid"):
        sim.epoch(Time(sec=1767225600, nanosec=500_000_000))
    assert sim.epoch(Time(sec=1767225590, nanosec=0)) == -10  # before t_start: the nodes range-check it
