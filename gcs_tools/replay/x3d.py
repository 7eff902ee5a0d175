"""The replay as X3D (VRML's successor, ISO/IEC 19775; XML encoding 19776-1).

The scene graph is Appendix F's: an ``SRC`` Transform holding the ``SRC_Cam``
Viewpoint and the model; its translation and rotation, and the rotations of
the rudder, elevons and flaps about their hinges, are driven by interpolators
from one TimeSensor (``Clock``, the flight's duration, looping) through
ROUTEs. The flight lives in an ``NED`` Transform that turns north-east-down
into X3D's y-up axes (x east, y up, z south).
"""

from __future__ import annotations

from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from gcs_tools.replay.frames import Frames
from gcs_tools.replay.geometry import matrix_axis_angle

#: X3D (x east, y up, z south) from NED
X3D_FROM_NED = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
#: the hinged parts and the actuator column of Frames.surfaces driving each
HINGED = (("Rudder", "rudder", 0), ("ElevonLeft", "elevon_left", 1),
          ("ElevonRight", "elevon_right", 2), ("FlapLeft", "flap_left", 3),
          ("FlapRight", "flap_right", 3))
#: Appendix F's Background (groundAngle, groundColor, skyAngle, skyColor)
BACKGROUND = {
    "groundAngle": "0.9 1.5 1.57",
    "groundColor": "0 0.8 0 0.174249 0.82 0.187362 0.467223 0.82 0.445801 "
                   "0.621997 0.67 0.600279",
    "skyAngle": "0.1 1.2 1.57",
    "skyColor": "0.76238 0.8 0.1427 0.277798 0.219779 0.7 0.222549 0.390234 0.7 "
                "0.60094 0.662637 0.69",
}


def euler_quaternions(euler: np.ndarray) -> np.ndarray:
    """Quaternions (n, 4: x y z w) of NED-from-body rotations Rz(psi) Ry(theta) Rx(phi)."""
    h = np.asarray(euler, dtype=float) / 2.0
    cr, sr = np.cos(h[:, 0]), np.sin(h[:, 0])
    cp, sp = np.cos(h[:, 1]), np.sin(h[:, 1])
    cy, sy = np.cos(h[:, 2]), np.sin(h[:, 2])
    return np.stack([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ], axis=1)


def quaternion_axis_angle(q: np.ndarray) -> np.ndarray:
    """Axis-angle rows (n, 4: x y z angle, angle in 0..pi) of unit quaternions (x y z w)."""
    q = np.where(q[:, 3:4] < 0, -q, q)
    s = np.linalg.norm(q[:, :3], axis=1)
    angle = 2.0 * np.arctan2(s, q[:, 3])
    small = s < 1e-12
    axis = np.where(small[:, None], np.array([0.0, 0.0, 1.0]), q[:, :3] / np.where(small, 1, s)
                    [:, None])
    return np.column_stack([axis, angle])


def _nums(a: Any, fmt: str = "%.6g") -> str:
    flat = np.asarray(a, dtype=float).ravel()
    return " ".join([fmt] * flat.size) % tuple(flat.tolist())


def _rows(a: np.ndarray, fmt: str) -> str:
    """Rows separated by commas (X3D's MF field style); non-finite values are refused."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    if not np.all(np.isfinite(a)):
        raise ValueError("non-finite value in an X3D field")
    if a.size == 0:
        return ""
    row = " ".join([fmt] * a.shape[1])
    return (", ".join([row] * a.shape[0])) % tuple(a.ravel().tolist())


def _colour(hexcol: str) -> str:
    h = hexcol.lstrip("#")
    return " ".join(f"{int(h[i:i + 2], 16) / 255:.3f}" for i in (0, 2, 4))


def _face(name: str, poly: list, colour: str, origin: list | None = None) -> str:
    p = np.asarray(poly, dtype=float) - (np.asarray(origin, float) if origin is not None else 0)
    idx = " ".join(str(i) for i in range(len(p))) + " -1"
    return (f'<Shape DEF="{name}_Shape"><Appearance><Material diffuseColor="{_colour(colour)}"/>'
            f'</Appearance><IndexedFaceSet solid="false" convex="true" coordIndex="{idx}">'
            f'<Coordinate point="{_rows(p, "%.5f")}"/></IndexedFaceSet></Shape>')


#: at most this many grid lines each way: a flight that departed (a position
#: running to 1e30 m) gets wider cells, not a grid that cannot be allocated
MAX_GRID_LINES = 200


def _grid(frames: Frames, cell: float = 1000.0) -> str:
    """Lines at altitude 0 (D = 0) in whole cells over the flight's horizontal extent
    (positions that are not finite left out; cells widened by powers of ten to keep
    at most :data:`MAX_GRID_LINES` lines each way)."""
    ne = frames.pos[:, :2]
    ne = ne[np.all(np.isfinite(ne), axis=1)]
    if ne.size == 0:
        ne = np.zeros((1, 2))
    lo, hi = ne.min(axis=0), ne.max(axis=0)
    while float(np.max((hi - lo) / cell)) + 5 > MAX_GRID_LINES:
        cell *= 10.0
    n0, e0 = np.floor(lo / cell) - 2
    n1, e1 = np.ceil(hi / cell) + 2
    pts, idx = [], []
    for n in np.arange(n0, n1 + 1):
        idx += [len(pts), len(pts) + 1, -1]
        pts += [(n * cell, e0 * cell, 0.0), (n * cell, e1 * cell, 0.0)]
    for e in np.arange(e0, e1 + 1):
        idx += [len(pts), len(pts) + 1, -1]
        pts += [(n0 * cell, e * cell, 0.0), (n1 * cell, e * cell, 0.0)]
    return (f'<Shape DEF="Ground_Grid"><Appearance><Material emissiveColor="0.9 0.9 0.9"/>'
            f'</Appearance><IndexedLineSet coordIndex="{" ".join(map(str, idx))}">'
            f'<Coordinate point="{_rows(np.array(pts), "%.1f")}"/></IndexedLineSet></Shape>')


def _path(name: str, pos: np.ndarray, colour: str) -> str:
    ok = np.all(np.isfinite(pos), axis=1)
    p = pos[ok]
    if len(p) < 2:
        return ""
    return (f'<Shape DEF="{name}"><Appearance><Material emissiveColor="{_colour(colour)}"/>'
            f'</Appearance><LineSet vertexCount="{len(p)}"><Coordinate point='
            f'"{_rows(p, "%.2f")}"/></LineSet></Shape>')


def render_x3d(frames: Frames, model: dict[str, Any], title: str) -> str:
    """The X3D document (XML encoding) of the flight."""
    from gcs_tools.replay.page import STYLE

    duration = max(frames.duration, 1.0 / frames.fps)
    key = _nums(frames.t / duration if frames.duration > 0 else np.zeros(frames.n), "%.7g")
    axis, angle = matrix_axis_angle(X3D_FROM_NED)
    cam = model["camera"]
    q = np.array(cam["quaternion"], dtype=float)
    cam_aa = quaternion_axis_angle(q[None, :])[0]
    parts = [
        f'<Transform DEF="WingBody" scale="1 1 {model["disc"]["thickness_ratio"]:g}">'
        f'<Shape><Appearance><Material diffuseColor="{_colour(STYLE["disc"])}"/></Appearance>'
        f'<Sphere radius="{model["disc"]["radius"]:g}"/></Shape></Transform>',
        _face("VTail", model["fin"]["polygon"], STYLE["tail"]),
        _face("HTailLeft", model["htail_left"]["polygon"], STYLE["tail"]),
        _face("HTailRight", model["htail_right"]["polygon"], STYLE["tail"]),
    ]
    interps = []
    routes = []
    for node, name, col in HINGED:
        p = model[name]
        colour = STYLE["flap"] if name.startswith("flap") else STYLE["control"]
        parts.append(f'<Transform DEF="{node}" translation="{_nums(p["hinge"])}">'
                     + _face(node, p["polygon"], colour, p["hinge"]) + "</Transform>")
        values = np.column_stack([np.tile(p["axis"], (frames.n, 1)), frames.surfaces[:, col]])
        interps.append(f'<OrientationInterpolator DEF="{node}_Angle" key="{key}" '
                       f'keyValue="{_rows(values, "%.6g")}"/>')
        routes.append((f"{node}_Angle", "value_changed", node, "set_rotation"))
    att = quaternion_axis_angle(euler_quaternions(frames.euler))
    interps[:0] = [
        f'<PositionInterpolator DEF="SRC_Position" key="{key}" '
        f'keyValue="{_rows(frames.pos, "%.3f")}"/>',
        f'<OrientationInterpolator DEF="SRC_Attitude" key="{key}" '
        f'keyValue="{_rows(att, "%.6g")}"/>',
    ]
    routes[:0] = [("SRC_Position", "value_changed", "SRC", "set_translation"),
                  ("SRC_Attitude", "value_changed", "SRC", "set_rotation")]
    routes = [("Clock", "fraction_changed", r[0], "set_fraction") for r in routes] + routes
    first = frames.pos[0]
    att0 = att[0]
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<!DOCTYPE X3D PUBLIC "ISO//Web3D//DTD X3D 3.3//EN" '
        '"https://www.web3d.org/specifications/x3d-3.3.dtd">',
        '<X3D profile="Immersive" version="3.3" '
        'xmlns:xsd="http://www.w3.org/2001/XMLSchema-instance" '
        'xsd:noNamespaceSchemaLocation="https://www.web3d.org/specifications/x3d-3.3.xsd">',
        "<head>",
        f'<meta name="title" content={quoteattr(title)}/>',
        '<meta name="generator" content="gcs_tools.replay (docs/replay.md)"/>',
        f'<meta name="description" content={quoteattr(f"{frames.n} frames at {frames.fps:g} fps, {frames.duration:.2f} s; " + "; ".join(f"{k}: {v}" for k, v in model["sources"].items()))}/>',  # noqa: E501
        "</head>",
        "<Scene>",
        f'<WorldInfo title={quoteattr(title)}/>',
        '<NavigationInfo type=\'"EXAMINE" "ANY"\'/>',
        "<Background " + " ".join(f'{k}="{v}"' for k, v in BACKGROUND.items()) + "/>",
        f'<Transform DEF="NED" rotation="{_nums(axis)} {angle:.7g}">',
        f'<Transform DEF="SRC" translation="{_nums(first, "%.3f")}" '
        f'rotation="{_nums(att0)}">',
        f'<Viewpoint DEF="SRC_Cam" description="SRC_Cam (chase)" jump="true" '
        f'position="{_nums(cam["position"])}" orientation="{_nums(cam_aa)}" '
        f'fieldOfView="{cam["fov_rad"]:g}"/>',
        *parts,
        "</Transform>",
        _grid(frames),
        _path("Flown_Path", frames.pos, STYLE["flown"]),
        _path("Reference_Path", frames.ref_pos, STYLE["reference"]),
        "</Transform>",
        f'<TimeSensor DEF="Clock" cycleInterval="{duration:.6g}" loop="true"/>',
        *interps,
        *(f'<ROUTE fromNode="{a}" fromField="{b}" toNode="{c}" toField="{d}"/>'
          for a, b, c, d in routes),
        "</Scene>",
        "</X3D>",
        "",
    ]
    return "\n".join(x for x in lines if x)
