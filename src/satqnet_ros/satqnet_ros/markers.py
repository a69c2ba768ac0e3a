""":class:`satqnet_core.scene.Layer` objects -> ``visualization_msgs/MarkerArray``.

One marker per layer, namespace = the layer's name, id 0, frame ``earth``
(ECEF metres, REP 105), per-point colours for the list types. Layers that
vanish from one frame to the next (the selected pair's path when the pair is
disconnected) are deleted by their namespace.

:func:`marker_array` builds the rclpy message (one Python object per point:
about 20 000 of them for the baseline, hundreds of milliseconds);
:func:`marker_array_cdr` writes the same message's serialized CDR bytes
straight from the numpy arrays (milliseconds), which ``Publisher.publish``
sends as they are. The viz node publishes the bytes, so a frame costs the
executor it shares with the lockstep pipeline next to nothing; a test checks
that rclpy deserializes the bytes to :func:`marker_array`'s message.
"""

import struct

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from .messages import FRAME_ID

__all__ = ["MARKER_TYPE", "layer_marker", "marker_array", "marker_array_cdr"]

MARKER_TYPE = {"sphere": Marker.SPHERE, "sphere_list": Marker.SPHERE_LIST,
               "line_list": Marker.LINE_LIST, "line_strip": Marker.LINE_STRIP}


def layer_marker(layer, stamp, frame_id=FRAME_ID):
    """The ``Marker`` of one layer (an empty list marker for an empty layer)."""
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.ns = layer.name
    m.id = 0
    m.type = MARKER_TYPE[layer.kind]
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    s = float(layer.scale_m)
    if layer.kind == "sphere":
        x, y, z = (float(v) for v in layer.points_m[0])
        m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
        m.scale.x = m.scale.y = m.scale.z = s
        r, g, b, a = (float(v) for v in layer.colors[0])
        m.color = ColorRGBA(r=r, g=g, b=b, a=a)
        return m
    m.scale.x = s
    if layer.kind == "sphere_list":
        m.scale.y = m.scale.z = s
    m.color.a = 1.0  # per-point colours below take over (rviz multiplies by color.a)
    m.points = [Point(x=x, y=y, z=z) for x, y, z in layer.points_m.tolist()]
    m.colors = [ColorRGBA(r=r, g=g, b=b, a=a) for r, g, b, a in layer.colors.tolist()]
    return m


def marker_array(layers, stamp, previous=(), frame_id=FRAME_ID):
    """``MarkerArray`` of a frame; DELETE markers for the namespaces in ``previous`` not drawn now."""
    out = MarkerArray()
    names = set()
    for layer in layers:
        out.markers.append(layer_marker(layer, stamp, frame_id))
        names.add(layer.name)
    for name in previous:
        if name not in names:
            d = Marker()
            d.header.stamp = stamp
            d.header.frame_id = frame_id
            d.ns, d.id, d.action = name, 0, Marker.DELETE
            out.markers.append(d)
    return out


class _Cdr:
    """Little-endian XCDR1 writer (alignment relative to the byte after the 4-byte encapsulation)."""

    def __init__(self):
        self.parts = [b"\x00\x01\x00\x00"]
        self.n = 0

    def _put(self, b):
        self.parts.append(b)
        self.n += len(b)

    def align(self, k):
        pad = -self.n % k
        if pad:
            self._put(b"\x00" * pad)

    def pack(self, fmt, *values, align):
        self.align(align)
        self._put(struct.pack("<" + fmt, *values))

    def string(self, text):
        b = text.encode() + b"\x00"
        self.pack("I", len(b), align=4)
        self._put(b)

    def array(self, arr, align):
        """A sequence of fixed-size structs given as a C-contiguous array (n, k)."""
        self.pack("I", arr.shape[0], align=4)
        if arr.shape[0]:
            self.align(align)
            self._put(np.ascontiguousarray(arr).tobytes())

    def header(self, sec, nanosec, frame_id):
        self.pack("iI", sec, nanosec, align=4)
        self.string(frame_id)

    def bytes(self):
        return b"".join(self.parts)


def _marker_cdr(w, ns, mtype, action, sec, nanosec, frame_id, position, scale, color, points, colors):
    w.header(sec, nanosec, frame_id)
    w.string(ns)
    w.pack("iii", 0, mtype, action, align=4)
    w.pack("7d", *position, 0.0, 0.0, 0.0, 1.0, align=8)  # pose: position, identity orientation
    w.pack("3d", *scale, align=8)
    w.pack("4f", *color, align=4)
    w.pack("iI", 0, 0, align=4)  # lifetime 0: forever
    w.pack("?", False, align=1)  # frame_locked
    w.array(points, 8)
    w.array(colors, 4)
    w.string("")  # texture_resource
    w.header(0, 0, "")  # texture: CompressedImage header, format, data
    w.string("")
    w.pack("I", 0, align=4)
    w.pack("I", 0, align=4)  # uv_coordinates
    w.string("")  # text
    w.string("")  # mesh_resource
    w.string("")  # mesh_file: filename, data
    w.pack("I", 0, align=4)
    w.pack("?", False, align=1)  # mesh_use_embedded_materials


_EMPTY3 = np.zeros((0, 3), np.float64)
_EMPTY4 = np.zeros((0, 4), np.float32)


def marker_array_cdr(layers, stamp, previous=(), frame_id=FRAME_ID):
    """Serialized ``MarkerArray`` (CDR bytes) that deserializes to ``marker_array(...)``. O(points)."""
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    names = [layer.name for layer in layers]
    gone = [name for name in previous if name not in names]
    w = _Cdr()
    w.pack("I", len(layers) + len(gone), align=4)
    for layer in layers:
        s = float(layer.scale_m)
        pts = np.asarray(layer.points_m, np.float64)
        cols = np.asarray(layer.colors, np.float32)
        if layer.kind == "sphere":
            _marker_cdr(w, layer.name, MARKER_TYPE["sphere"], Marker.ADD, sec, nanosec, frame_id, pts[0], (s, s, s),
                        cols[0], _EMPTY3, _EMPTY4)
        else:
            scale = (s, s, s) if layer.kind == "sphere_list" else (s, 0.0, 0.0)
            _marker_cdr(w, layer.name, MARKER_TYPE[layer.kind], Marker.ADD, sec, nanosec, frame_id, (0.0, 0.0, 0.0),
                        scale, (0.0, 0.0, 0.0, 1.0), pts, cols)
    for name in gone:
        _marker_cdr(w, name, Marker.ARROW, Marker.DELETE, sec, nanosec, frame_id, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                    (0.0, 0.0, 0.0, 0.0), _EMPTY3, _EMPTY4)
    return w.bytes()
