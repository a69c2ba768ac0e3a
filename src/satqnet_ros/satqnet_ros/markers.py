""":class:`satqnet_core.scene.Layer` objects -> ``visualization_msgs/MarkerArray``.

One marker per layer, namespace = the layer's name, id 0, frame ``earth``
(ECEF metres, REP 105), per-point colours for the list types. Layers that
vanish from one frame to the next (the selected pair's path when the pair is
disconnected) are deleted by their namespace.
"""

from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from .messages import FRAME_ID

__all__ = ["MARKER_TYPE", "layer_marker", "marker_array"]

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
