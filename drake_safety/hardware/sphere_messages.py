"""Obstacle spheres (``SphereSet``) as an LCM ``drake.lcmt_point_cloud`` message.

Message layout (one point per sphere; little-endian, packed, ``point_step`` = 36 bytes):

    =============  ========  ===========  =====================================================
    field          datatype  byte_offset  meaning
    =============  ========  ===========  =====================================================
    x, y, z        FLOAT32   0, 4, 8      centre p_WC in the world frame W [m]
    radius         FLOAT32   12           radius [m], >= 0
    vx, vy, vz     FLOAT32   16, 20, 24   centre velocity v_WC in W [m/s]
    obstacle_id    INT32     28           id of the obstacle (person, object) of the sphere
    region         INT32     32           body-region code (bodies/body_regions.py), -1: none
    =============  ========  ===========  =====================================================

* ``frame_name`` = "world"; ``width`` = N (the number of spheres), ``height`` = 1;
  ``row_step`` = ``data_size`` = 36 N; ``num_fields`` = 9 (each ``count`` 1); no filler.
* ``utime`` = the set's measurement stamp in integer microseconds (``round(stamp * 1e6)``),
  not the time the message was sent: the receiver checks staleness against it.
* ``flags``: ``IS_STRICTLY_FINITE`` is set when every value is finite; ``IS_BIGENDIAN`` is
  never set (a big-endian message is refused).
* "No sample yet" (a set stamped ``NO_SAMPLE_STAMP`` = -1e9 s, systems/sphere_perception.py)
  is sent as is: no spheres (or whatever the set holds) with ``utime`` = ``NO_SAMPLE_UTIME``
  (-10**15 µs), which decodes back to ``NO_SAMPLE_STAMP`` exactly; a receiver treats it as
  stale perception. A set with a non-finite stamp is sent with that utime as well.
* An invalid set (NaN/inf values, ``SphereSet.problems()``) is encoded as it is, without
  ``IS_STRICTLY_FINITE``; ``DecodeSpheres`` refuses it, so the receiving side reports a fault
  instead of using it.

Precision: centres, radii and velocities are float32 on the wire (relative rounding 6e-8,
i.e. < 0.1 µm at 1 m from the origin, far below any perception noise); decoded values are
float64 copies of the float32 values. Ids and region codes are int32 (an id outside the
int32 range is refused by ``EncodeSpheres``).

Rate: one message per perception sample (the publisher's period, typically the perception
rate, e.g. 30-1000 Hz).
"""

from __future__ import annotations

import math

import numpy as np
from drake import lcmt_point_cloud, lcmt_point_cloud_field

from drake_safety.bodies.body_regions import BODY_REGIONS, NO_REGION
from drake_safety.core.spheres import SphereSet
from drake_safety.systems.sphere_perception import NO_SAMPLE_STAMP

#: The message's frame (every vector is in the world frame W).
FRAME_NAME = "world"

#: ``utime`` of a set stamped ``NO_SAMPLE_STAMP`` ("no sample yet") [µs].
NO_SAMPLE_UTIME = round(NO_SAMPLE_STAMP * 1e6)

_F32 = lcmt_point_cloud_field.FLOAT32
_I32 = lcmt_point_cloud_field.INT32

#: (name, datatype) of each field, in order; each is 4 bytes, packed.
FIELDS: tuple[tuple[str, int], ...] = (
    ("x", _F32), ("y", _F32), ("z", _F32), ("radius", _F32),
    ("vx", _F32), ("vy", _F32), ("vz", _F32),
    ("obstacle_id", _I32), ("region", _I32),
)

#: Bytes per sphere.
POINT_STEP = 4 * len(FIELDS)

_DTYPE = np.dtype({"names": [name for name, _ in FIELDS],
                   "formats": ["<f4" if kind == _F32 else "<i4" for _, kind in FIELDS],
                   "offsets": [4 * k for k in range(len(FIELDS))],
                   "itemsize": POINT_STEP})
_DATATYPE_NAMES = {getattr(lcmt_point_cloud_field, name): name
                   for name in ("INT8", "UINT8", "INT16", "UINT16", "INT32", "UINT32",
                                "FLOAT32", "FLOAT64")}
_INT32_MIN, _INT32_MAX = -(2 ** 31), 2 ** 31 - 1
_MAX_ABS_UTIME = 2 ** 62  # well inside int64


class SphereMessageError(ValueError):
    """An ``lcmt_point_cloud`` that is no well-formed sphere message (the text says why)."""


def StampToUtime(stamp: float) -> int:
    """A stamp [s] as a message ``utime`` [µs]: rounded to the microsecond; a non-finite or
    out-of-range stamp gives ``NO_SAMPLE_UTIME`` (stale)."""
    if not math.isfinite(stamp) or abs(stamp) * 1e6 >= _MAX_ABS_UTIME:
        return NO_SAMPLE_UTIME
    return round(stamp * 1e6)


def EncodeSpheres(spheres: SphereSet, utime: int | None = None) -> lcmt_point_cloud:
    """The message of a sphere set (layout: the module docstring).

    Args:
        spheres: the set (an invalid one is encoded as it is, see the module docstring).
        utime: the message's ``utime`` [µs]; None (the default) gives the set's stamp,
            ``StampToUtime(spheres.stamp)``. Give it only to restamp the set (the receiver
            takes it as the measurement time).

    Raises:
        SphereMessageError: an obstacle id or region code outside the int32 range, or a
            utime that is no integer.
    """
    n = len(spheres)
    if utime is None:
        utime = StampToUtime(spheres.stamp)
    elif isinstance(utime, bool) or not isinstance(utime, (int, np.integer)):
        raise SphereMessageError(f"EncodeSpheres: utime must be an integer [µs], got {utime!r}")
    for name in ("obstacle_ids", "regions"):
        a = getattr(spheres, name)
        if n and (a.min() < _INT32_MIN or a.max() > _INT32_MAX):
            raise SphereMessageError(f"EncodeSpheres: SphereSet.{name} must fit in int32 "
                                     f"(got [{a.min()}, {a.max()}])")
    points = np.zeros(n, _DTYPE)
    for k, axis in enumerate("xyz"):
        points[axis] = spheres.p_WC[:, k]
        points["v" + axis] = spheres.v_WC[:, k]
    points["radius"] = spheres.radii
    points["obstacle_id"] = spheres.obstacle_ids
    points["region"] = spheres.regions

    msg = lcmt_point_cloud()
    msg.utime = int(utime)
    msg.frame_name = FRAME_NAME
    msg.width = n
    msg.height = 1
    msg.point_step = POINT_STEP
    msg.row_step = POINT_STEP * n
    msg.fields = []
    for k, (name, kind) in enumerate(FIELDS):
        field = lcmt_point_cloud_field()
        field.name = name
        field.byte_offset = 4 * k
        field.datatype = kind
        field.count = 1
        msg.fields.append(field)
    msg.num_fields = len(msg.fields)
    floats = [points[name] for name, kind in FIELDS if kind == _F32]
    finite = all(np.isfinite(f).all() for f in floats)
    msg.flags = lcmt_point_cloud.IS_STRICTLY_FINITE if finite else 0
    msg.data = points.tobytes()
    msg.data_size = len(msg.data)
    msg.filler = b""
    msg.filler_size = 0
    return msg


def _describe_field(name, datatype, byte_offset, count) -> str:
    kind = _DATATYPE_NAMES.get(datatype, f"datatype {datatype}")
    return f"({name!r}, {kind}, offset {byte_offset}, count {count})"


def _layout_problems(msg) -> list[str]:
    out = []
    if msg.frame_name != FRAME_NAME:
        out.append(f"frame_name is {msg.frame_name!r}, expected {FRAME_NAME!r}")
    if msg.flags & lcmt_point_cloud.IS_BIGENDIAN:
        out.append("IS_BIGENDIAN is set: only little-endian data is supported")
    fields = list(msg.fields)
    if msg.num_fields != len(fields):
        out.append(f"num_fields is {msg.num_fields} but {len(fields)} fields are listed")
    if len(fields) != len(FIELDS):
        out.append(f"{len(fields)} fields ({', '.join(repr(f.name) for f in fields)}), "
                   f"expected {len(FIELDS)} ({', '.join(repr(n) for n, _ in FIELDS)})")
    else:
        for k, (field, (name, kind)) in enumerate(zip(fields, FIELDS, strict=True)):
            got = (field.name, field.datatype, field.byte_offset, field.count)
            if got != (name, kind, 4 * k, 1):
                out.append(f"field {k} is {_describe_field(*got)}, expected "
                           f"{_describe_field(name, kind, 4 * k, 1)}")
    if msg.height != 1:
        out.append(f"height is {msg.height}, expected 1")
    if msg.width < 0:
        out.append(f"width is {msg.width}, expected >= 0")
    if msg.point_step != POINT_STEP:
        out.append(f"point_step is {msg.point_step} bytes, expected {POINT_STEP}")
    if msg.row_step != msg.width * POINT_STEP:
        out.append(f"row_step is {msg.row_step} bytes, expected width * point_step = "
                   f"{msg.width * POINT_STEP}")
    data = bytes(msg.data)
    if msg.data_size != len(data):
        out.append(f"data_size is {msg.data_size} but data has {len(data)} bytes")
    if len(data) != msg.width * POINT_STEP:
        out.append(f"data has {len(data)} bytes, expected width * point_step = "
                   f"{msg.width} * {POINT_STEP} = {msg.width * POINT_STEP}")
    return out


def _value_problems(points: np.ndarray) -> list[str]:
    out = []
    for name, kind in FIELDS:
        if kind == _F32:
            bad = np.flatnonzero(~np.isfinite(points[name]))
            if bad.size:
                out.append(f"{name} is NaN or inf at sphere(s) {bad[:5].tolist()}")
    bad = np.flatnonzero(points["radius"] < 0)
    if bad.size:
        out.append(f"radius is negative at sphere(s) {bad[:5].tolist()}")
    regions = points["region"]
    bad = np.flatnonzero((regions < NO_REGION) | (regions >= len(BODY_REGIONS)))
    if bad.size:
        out.append(f"region is no body-region code in [{NO_REGION}, {len(BODY_REGIONS) - 1}] "
                   f"at sphere(s) {bad[:5].tolist()}")
    return out


def DecodeSpheres(msg: lcmt_point_cloud) -> SphereSet:
    """The sphere set of a message (layout: the module docstring), validated.

    The stamp is ``msg.utime / 1e6`` [s] (``NO_SAMPLE_UTIME`` gives ``NO_SAMPLE_STAMP``);
    values are the float32 values as float64.

    Raises:
        SphereMessageError: anything that is not the layout exactly (frame name, endianness,
            the fields' names, types, offsets and counts, height, point_step, row_step,
            data_size or a data length other than width * point_step), NaN or inf values,
            negative radii or region codes outside [-1, 11]. The message lists every problem
            found.
    """
    if not isinstance(msg, lcmt_point_cloud):
        raise SphereMessageError(f"DecodeSpheres: expected a drake.lcmt_point_cloud, got "
                                 f"{type(msg).__name__}")
    problems = _layout_problems(msg)
    if problems:
        raise SphereMessageError("malformed sphere message: " + "; ".join(problems))
    points = np.frombuffer(bytes(msg.data), _DTYPE, count=msg.width)
    problems = _value_problems(points)
    if problems:
        raise SphereMessageError("invalid sphere message: " + "; ".join(problems))
    p_WC = np.stack([points[a].astype(np.float64) for a in "xyz"], axis=1).reshape(-1, 3)
    v_WC = np.stack([points["v" + a].astype(np.float64) for a in "xyz"], axis=1).reshape(-1, 3)
    stamp = msg.utime / 1e6  # exact for NO_SAMPLE_UTIME (and any whole number of µs)
    return SphereSet(p_WC, points["radius"].astype(np.float64), v_WC,
                     points["obstacle_id"].astype(np.int64), stamp,
                     regions=points["region"].astype(np.int64))
