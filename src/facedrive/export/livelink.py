"""Rig weight curves as a Live Link Face CSV: ARKit's 52 blendshape curves for Unreal, Unity and others.

Live Link Face (Epic Games' iPhone capture app) records a take as a CSV that Unreal's
LiveLinkFaceImporter, MetaHuman tools, Unity and many DCC scripts read. Its columns are::

    Timecode, BlendShapeCount, <52 ARKit blendshapes>, HeadYaw, HeadPitch, HeadRoll,
    LeftEyeYaw, LeftEyePitch, LeftEyeRoll, RightEyeYaw, RightEyePitch, RightEyeRoll

:data:`LIVE_LINK_FACE_COLUMNS` is that header exactly as the app writes it (quoted, for
example, by the Live Link Face CSV readers for Blender and Unity; the blendshape names are
ARKit's ``ARFaceAnchor.BlendShapeLocation`` cases, capitalised, in the order of Unreal's
``EARFaceBlendShape``, except that the app's CSV lists ``JawRight`` before ``JawLeft`` and
``MouthRight`` before ``MouthLeft``). ``BlendShapeCount`` is 61 (52 + 9 head and eye values) on
every row. ``Timecode`` is ``HH:MM:SS:FF.mmm``: the frame ``FF`` within the second, counted at
the timecode rate, and the thousandths ``mmm`` of a frame (the sub-frame) that the frame's
exact time lies past it.

The curves come from a rig fit (:func:`facedrive.export.rig.fit_rig`): the rig's shape names
are mapped to ARKit's automatically when they are ARKit-style (``browDown_L`` ->
``BrowDownLeft``, ``jawOpen`` -> ``JawOpen``, ``eyeBlink_R`` -> ``EyeBlinkRight``; case and
the ``_L`` / ``_R`` / ``Left`` / ``Right`` / ``.L`` / ``.R`` suffixes do not matter), or by a
JSON object shape name -> ARKit name (``null`` leaves a shape out) that overrides the automatic
choice. Several shapes on one curve (ARKit's one ``BrowInnerUp`` for a rig's left and right
halves) give it their mean. Shapes that map to no curve and curves no shape drives are
reported by name; a rig of which no shape maps is refused, never written as zeros.

Head columns. When the take was stabilised, the rigid head motion that stabilisation removed
(its rotation per frame, reference pose -> frame, expressed in the mesh's axes) is written as
``HeadYaw``, ``HeadPitch``, ``HeadRoll`` (:func:`head_angles`): the intrinsic decomposition
``R = R_y(yaw) R_x(pitch) R_z(roll)`` in ARKit's face-anchor axes, which are the mesh's
(+x the face's own left, +y up, +z out of the face), each a right-handed rotation about that
axis (yaw > 0 turns the nose toward the face's left, pitch > 0 tips it down, roll > 0 tilts
the top of the head toward the face's right), in Live Link Face's unit: the angle over 180
degrees (Unreal's ARKit source maps -180..180 degrees to -1..1). Frames without a head pose,
and takes that were not stabilised, have zeros there. The eye rotation columns are zero:
markers do not track the eyeballs (a rig's ``eyeLook*`` shapes are in the blendshape columns).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..limits import load_json
from ..errors import FaceDriveError, positive_number
from ..files import atomic_write
from ._frames import _checked_suffix

__all__ = ["ARKIT_BLENDSHAPES", "LIVE_LINK_FACE_COLUMNS", "HEAD_AND_EYE_COLUMNS", "ArkitMapping", "arkit_mapping",
           "read_curves_map", "write_livelink_csv", "livelink_timecodes", "head_angles", "head_rotations"]

#: ARKit's 52 blendshapes in the column order of Live Link Face's CSV.
ARKIT_BLENDSHAPES = (
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft", "EyeSquintLeft",
    "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight", "EyeLookOutRight", "EyeLookUpRight",
    "EyeSquintRight", "EyeWideRight", "JawForward", "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel",
    "MouthPucker", "MouthRight", "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft",
    "MouthFrownRight", "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft", "MouthPressRight",
    "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft", "MouthUpperUpRight", "BrowDownLeft",
    "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft",
    "CheekSquintRight", "NoseSneerLeft", "NoseSneerRight", "TongueOut",
)
#: Head and eye rotations after the blendshapes (zero here: a rig fit has none).
HEAD_AND_EYE_COLUMNS = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
                        "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
#: The whole header of a Live Link Face CSV.
LIVE_LINK_FACE_COLUMNS = ("Timecode", "BlendShapeCount", *ARKIT_BLENDSHAPES, *HEAD_AND_EYE_COLUMNS)
_BLENDSHAPE_COUNT = len(ARKIT_BLENDSHAPES) + len(HEAD_AND_EYE_COLUMNS)  # 61, as the app writes it
_SIDE = re.compile(r"^(?P<stem>.+?)[_.\s-]?(?P<side>L|R|Left|Right)$", re.IGNORECASE)
_BY_KEY = {name.lower(): name for name in ARKIT_BLENDSHAPES}


@dataclass(frozen=True)
class ArkitMapping:
    """Which rig shapes drive which ARKit curve.

    Attributes
    ----------
    sources : dict of str -> tuple of int
        ARKit name -> indices of the rig shapes whose mean weight is its curve.
    unmapped : tuple of str
        Rig shapes on no curve.
    undriven : tuple of str
        ARKit curves no shape drives (written as 0).
    """

    sources: dict
    unmapped: tuple[str, ...]
    undriven: tuple[str, ...]


def _automatic(name: str) -> str | None:
    """The ARKit name of an ARKit-style shape name, or None."""
    found = _BY_KEY.get(name.lower())
    if found is not None:
        return found
    side = _SIDE.match(name)
    if side is None:
        return None
    suffix = "Left" if side["side"].lower() in ("l", "left") else "Right"
    return _BY_KEY.get((side["stem"] + suffix).lower()) or _BY_KEY.get(side["stem"].lower())


def read_curves_map(path) -> dict:
    """A ``--curves-map`` file: a JSON object rig shape name -> ARKit name, or null to leave the shape out.

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> from facedrive.export.livelink import read_curves_map
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "map.json"
    >>> _ = path.write_text(json.dumps({"smile_left": "MouthSmileLeft", "extra": None}))
    >>> read_curves_map(path)
    {'smile_left': 'MouthSmileLeft', 'extra': None}
    """
    path = Path(path)
    if not path.is_file():
        raise FaceDriveError(f"--curves-map {path}: no such file")
    data = load_json(path, f"--curves-map {path}")
    if not isinstance(data, dict) or not all(v is None or isinstance(v, str) for v in data.values()):
        raise FaceDriveError(f"--curves-map {path}: expected a JSON object rig shape name -> ARKit name (or null)")
    for shape, target in data.items():
        if target is not None and target not in ARKIT_BLENDSHAPES:
            raise FaceDriveError(f"--curves-map {path}: {target!r} (for {shape!r}) is not one of ARKit's 52 "
                                 f"blendshape names (EyeBlinkLeft, ..., TongueOut)")
    return data


def arkit_mapping(names, overrides: dict | None = None, *, source: str = "rig") -> ArkitMapping:
    """Map a rig's shape names onto ARKit's 52 curves (automatic for ARKit-style names; ``overrides`` first).

    Parameters
    ----------
    names : sequence of str
        The rig's shape names.
    overrides : dict of str -> str or None, optional
        Shape name -> ARKit name, or None to leave the shape out (see :func:`read_curves_map`).
    source : str
        Named in the errors.

    Returns
    -------
    ArkitMapping

    Raises
    ------
    FaceDriveError
        When no shape maps to any curve, or an override names a shape the rig lacks.

    Examples
    --------
    >>> from facedrive.export.livelink import arkit_mapping
    >>> found = arkit_mapping(["browDown_L", "jawOpen", "browInnerUp_L", "browInnerUp_R", "wrinkle"])
    >>> found.sources["BrowDownLeft"], found.sources["BrowInnerUp"], found.unmapped
    ((0,), (2, 3), ('wrinkle',))
    """
    names = [str(n) for n in names]
    overrides = dict(overrides or {})
    absent = [s for s in overrides if s not in names]
    if absent:
        raise FaceDriveError(f"--curves-map: the {source} has no shape {absent[0]!r}")
    sources: dict[str, list[int]] = {}
    unmapped = []
    for k, name in enumerate(names):
        target = overrides[name] if name in overrides else _automatic(name)
        if target is None:
            unmapped.append(name)
        else:
            sources.setdefault(target, []).append(k)
    if not sources:
        shown = ", ".join(repr(n) for n in names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        raise FaceDriveError(f"{source}: no shape name maps to an ARKit blendshape ({shown}); name them ARKit-style "
                             f"(eyeBlink_L, jawOpen, ...) or give --curves-map JSON (shape name -> ARKit name)")
    ordered = {arkit: tuple(sources[arkit]) for arkit in ARKIT_BLENDSHAPES if arkit in sources}
    undriven = tuple(a for a in ARKIT_BLENDSHAPES if a not in sources)
    return ArkitMapping(ordered, tuple(unmapped), undriven)


def livelink_timecodes(n_frames: int, frame_rate: float) -> list[str]:
    """``HH:MM:SS:FF.mmm`` of frames ``0 .. n_frames - 1``, as Live Link Face writes its Timecode column.

    Integer rates and the NTSC rates (24, 30, 60 / 1.001) count frames at their nominal
    integer rate (non-drop-frame), sub-frame ``.000``. Any other rate places each frame's
    exact time ``f / frame_rate`` on a timecode of the next integer rate, with the sub-frame
    in thousandths.

    Examples
    --------
    >>> from facedrive.export.livelink import livelink_timecodes
    >>> livelink_timecodes(3, 30.0)
    ['00:00:00:00.000', '00:00:00:01.000', '00:00:00:02.000']
    >>> livelink_timecodes(2, 29.97)[1], livelink_timecodes(31, 30.0)[30]
    ('00:00:00:01.000', '00:00:01:00.000')
    >>> livelink_timecodes(2, 12.5)
    ['00:00:00:00.000', '00:00:00:01.040']
    """
    rate = positive_number(frame_rate, "frame_rate")
    frames = np.arange(n_frames)
    nominal = round(rate)
    ntsc = round(rate * 1.001)
    # 29.97 and 23.976 as written stand for 30 / 1.001 and 24 / 1.001
    if abs(rate - nominal) < 1e-9 or abs(rate * 1.001 - ntsc) < 1e-3 and ntsc % 6 == 0:
        base = nominal if abs(rate - nominal) < 1e-9 else ntsc
        counted, subframe = frames, np.zeros(n_frames, dtype=np.int64)
    else:
        base = int(np.ceil(rate))
        position = frames * (base / rate)  # the frame's time in timecode frames
        counted = np.floor(position + 1e-9).astype(np.int64)
        subframe = np.round((position - counted) * 1000).astype(np.int64)
        carry = subframe >= 1000
        counted, subframe = counted + carry, np.where(carry, 0, subframe)
    seconds, frame = np.divmod(counted, base)
    minutes, second = np.divmod(seconds, 60)
    hour, minute = np.divmod(minutes, 60)
    return [f"{h:02d}:{m:02d}:{s:02d}:{f:02d}.{u:03d}"
            for h, m, s, f, u in zip(hour, minute, second, frame, subframe, strict=True)]


def head_angles(rotations) -> np.ndarray:
    """Live Link Face's ``HeadYaw``, ``HeadPitch``, ``HeadRoll`` of head rotations (see the module notes).

    Parameters
    ----------
    rotations : (F, 3, 3) array
        Head rotation per frame in the mesh's axes (+x the face's left, +y up, +z forward);
        NaN for a frame without a pose.

    Returns
    -------
    (F, 3) float64
        Yaw, pitch and roll over 180 degrees (so in [-1, 1]), with ``R = R_y(yaw) R_x(pitch) R_z(roll)``;
        0 where the rotation is NaN.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.export.livelink import head_angles
    >>> a = np.deg2rad(18.0)  # a turn of 18 degrees about +y (up): the nose toward the face's left
    >>> turn = np.array([[[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]])
    >>> head_angles(turn).round(6).tolist()
    [[0.1, 0.0, 0.0]]
    """
    r = np.asarray(rotations, dtype=np.float64)
    if r.ndim != 3 or r.shape[1:] != (3, 3):
        raise FaceDriveError(f"head rotations: expected shape (F, 3, 3), got {r.shape}")
    yaw = np.arctan2(r[:, 0, 2], r[:, 2, 2])
    pitch = np.arcsin(np.clip(-r[:, 1, 2], -1.0, 1.0))
    roll = np.arctan2(r[:, 1, 0], r[:, 1, 1])
    angles = np.stack([yaw, pitch, roll], axis=1) / np.pi
    return np.where(np.isfinite(angles), angles, 0.0) + 0.0  # + 0.0: no "-0.0" in the file


def head_rotations(result):
    """The head rotations per frame in the mesh's axes of an animated take, or None when it was not stabilised.

    Parameters
    ----------
    result : facedrive.animate.AnimationResult
        Its ``stabilisation`` (the head motion removed) and, when retargeted, its
        ``retargeter`` (which expresses the actor's head motion in the mesh's frame).

    Returns
    -------
    (F, 3, 3) float64 or None
        NaN on frames without a head pose.
    """
    stabilisation = getattr(result, "stabilisation", None)
    if stabilisation is None:
        return None
    rotations, translations = stabilisation.rotations, stabilisation.translations
    retargeter = getattr(result, "retargeter", None)
    if retargeter is not None:
        rotations, _ = retargeter.pose_to_mesh(rotations, translations)
    return np.asarray(rotations, dtype=np.float64)


def write_livelink_csv(path, weights, names, frame_rate: float, *, overrides: dict | None = None,
                       source: str = "rig", head=None) -> ArkitMapping:
    """Write rig weight curves as a Live Link Face CSV (see the module notes for the layout).

    Parameters
    ----------
    path : str or Path
        Ending in ``.csv``; written atomically.
    weights : (F, K) array
        The rig fit's weights (:attr:`facedrive.export.rig.RigFit.weights`).
    names : sequence of str
        The K shape names.
    frame_rate : float
    overrides : dict, optional
        Shape name -> ARKit name (or None), from :func:`read_curves_map`.
    source : str
        Named in the errors.
    head : (F, 3, 3) array, optional
        Head rotation per frame in the mesh's axes (NaN where unknown), written as the head
        columns (:func:`head_angles`); zeros without it.

    Returns
    -------
    ArkitMapping
        Which shapes went where, and which were left out.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.export.livelink import write_livelink_csv
    >>> found = write_livelink_csv("/tmp/curves.csv", np.array([[0.5, 0.25]]), ["jawOpen", "eyeBlink_L"], 60.0)
    >>> lines = open("/tmp/curves.csv").read().splitlines()
    >>> lines[0].split(",")[:4], lines[1].split(",")[:4]
    (['Timecode', 'BlendShapeCount', 'EyeBlinkLeft', 'EyeLookDownLeft'], ['00:00:00:00.000', '61', '0.25000000', '0.00000000'])
    """
    path = Path(path)
    _checked_suffix(path, (".csv",), "Live Link Face CSV")
    weights = np.asarray(weights, dtype=np.float64)
    names = [str(n) for n in names]
    if weights.ndim != 2 or weights.shape[1] != len(names) or len(weights) == 0:
        raise FaceDriveError(f"weights: expected shape (F, {len(names)}) with F >= 1, got {weights.shape}")
    if not np.isfinite(weights).all():
        raise FaceDriveError("weights: hold NaN or infinite values")
    mapping = arkit_mapping(names, overrides, source=source)
    curves = np.zeros((len(weights), len(ARKIT_BLENDSHAPES)))
    for column, arkit in enumerate(ARKIT_BLENDSHAPES):
        if arkit in mapping.sources:
            curves[:, column] = weights[:, list(mapping.sources[arkit])].mean(axis=1)
    extra = np.zeros((len(weights), len(HEAD_AND_EYE_COLUMNS)))
    if head is not None:
        angles = head_angles(head)
        if len(angles) != len(weights):
            raise FaceDriveError(f"head: {len(angles)} rotations for {len(weights)} frames")
        extra[:, :3] = angles
    cells = np.char.mod("%.8f", np.concatenate([curves, extra], axis=1))
    rows = [f"{code},{_BLENDSHAPE_COUNT},{','.join(row)}"
            for code, row in zip(livelink_timecodes(len(weights), frame_rate), cells, strict=True)]
    text = ",".join(LIVE_LINK_FACE_COLUMNS) + "\n" + "\n".join(rows) + "\n"
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return mapping
