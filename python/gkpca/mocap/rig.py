"""What a rig's names and channels mean: sides, the body's root, length units, reference frames.

Motion-capture files differ in conventions that are not in the format itself:

* which side a joint is on (``LeftArm``, ``LThumb``, ``lfemur``, ``UpperLeg_L``,
  ``hand.R``, ``Bip01 L Thigh``, ``HandLeft``): :func:`joint_side`;
* which node really carries the body's world position and orientation (a
  static dummy root such as Bandai-Namco's ``joint_Root`` hands that role to
  its only child ``Hips``): :func:`body_root`;
* the length unit (BVH has none; CMU's cgspeed conversions and Bandai-Namco's
  files follow known conventions, ASF files say ``:units length``):
  :func:`known_unit_mm`, :func:`asf_unit_mm`;
* whether the first frame is a made-up reference pose (cgspeed):
  :func:`is_reference_frame`.

See ``docs/mocap.md`` (section "Any rig") for the decisions and their reasons.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "joint_side",
    "body_root",
    "known_unit_mm",
    "asf_unit_mm",
    "is_reference_frame",
    "CMU_UNIT_MM",
    "Side",
]

Side = Literal["left", "right", "centre"]

#: Millimetres per CMU length unit: ASF ``:units length 0.45`` means 0.45 units per inch,
#: so one unit is 25.4 / 0.45 mm (cgspeed's BVH conversions keep the ASF numbers).
CMU_UNIT_MM = 25.4 / 0.45

# Body-part words that may follow a bare one-letter side prefix in lower case (ASF: "lfemur",
# "rhipjoint"; Poser: "lShldr" splits into "l" + "Shldr" anyway).
_PARTS = frozenset(
    """hip hipjoint femur tibia fibula foot toes toe toebase clavicle collar humerus radius
    ulna wrist hand fingers finger thumb index middle ring pinky palm shoulder shldr arm
    upperarm forearm lowerarm elbow leg upleg upperleg lowerleg thigh shin calf knee ankle
    heel ball eye ear breast buttock scapula""".split()
)
_TOKEN = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|[0-9]+")


def _tokens(name: str) -> list[str]:
    """Words of a joint name: split at separators and camel-case boundaries."""
    out: list[str] = []
    for part in re.split(r"[^A-Za-z0-9]+", name):
        out += _TOKEN.findall(part)
    return out


def joint_side(name: str) -> Side:
    """Which side of the body a joint (or end site) is on, from its name.

    Prefixes and suffixes alike, any separator or camel case: ``Left``/``Right``
    (``LeftUpLeg``, ``HandLeft``, ``left_knee``), a one-letter ``L``/``R`` word
    (``LThumb``, ``L_Hand``, ``UpperLeg_L``, ``hand.R``, ``Bip01 L Thigh``,
    ``lShldr``) and the lower-case Acclaim style (``lfemur``, ``rhipjoint``:
    ``l``/``r`` glued to a body-part word). Anything else is ``"centre"``
    (``Hips``, ``LowerBack``, ``joint_Root``, ``root``). The first side word wins.

    Parameters
    ----------
    name : str

    Returns
    -------
    {"left", "right", "centre"}

    Examples
    --------
    >>> [joint_side(n) for n in ("LeftArm", "LThumb", "lfemur", "UpperLeg_L", "hand.R")]
    ['left', 'left', 'left', 'left', 'right']
    >>> [joint_side(n) for n in ("Hips", "LowerBack", "joint_Root", "rhipjoint_end")]
    ['centre', 'centre', 'centre', 'right']
    """
    for tok in _tokens(str(name)):
        low = tok.lower()
        if low.startswith("left") or low == "l":
            return "left"
        if low.startswith("right") or low == "r":
            return "right"
        if len(low) > 1 and low[0] in "lr" and low[1:] in _PARTS:
            return "left" if low[0] == "l" else "right"
    return "centre"


def _constant(a: NDArray[np.float64], scale: float) -> bool:
    """Whether ``a`` (frames first) is the same in every frame, to 1e-9 of ``scale``."""
    return bool(np.all(np.abs(a - a[:1]) <= 1e-9 * max(scale, 1.0)))


def body_root(
    parents: NDArray[np.int64],
    end_site: NDArray[np.bool_],
    rotations: NDArray[np.float64],
    translations: NDArray[np.float64],
) -> int:
    """Index of the node that carries the body's world position and orientation.

    Starting at the root (node 0): while the node is static (its rotation and
    translation are the same in every frame) and has exactly one child, which
    is a joint, the role passes to that child. Bandai-Namco's ``joint_Root``
    (six channels, all 0) hands it to ``Hips``; a CMU ``Hips`` keeps it. A
    one-frame take cannot tell a dummy from a root that happens to be still:
    there node 0 keeps the role (slices of a longer take keep the take's).
    Nodes are in depth-first order, so every node after the returned index
    descends from it.

    Parameters
    ----------
    parents : ndarray of int, shape (n_nodes,)
    end_site : ndarray of bool, shape (n_nodes,)
    rotations : ndarray, shape (n_frames, n_nodes, 3, 3)
        Local rotations (the root's: its world orientation).
    translations : ndarray, shape (n_frames, n_nodes, 3)
        Local translations (the root's: its world position).

    Returns
    -------
    int

    Examples
    --------
    >>> import numpy as np
    >>> parents, ends = np.array([-1, 0, 1, 1]), np.array([False, False, False, True])
    >>> R = np.broadcast_to(np.eye(3), (5, 4, 3, 3)).copy()
    >>> t = np.zeros((5, 4, 3))
    >>> t[:, 1, 2] = np.arange(5.0)  # node 1 walks, node 0 stays
    >>> body_root(parents, ends, R, t)
    1
    >>> t[:, 0, 2] = np.arange(5.0)  # now node 0 moves too: it is the real root
    >>> body_root(parents, ends, R, t)
    0
    """
    n = len(parents)
    if len(rotations) < 2:
        return 0
    scale = float(np.max(np.abs(translations), initial=0.0))
    node = 0
    while True:
        kids = np.flatnonzero(parents == node)
        if len(kids) != 1 or end_site[kids[0]]:
            return node
        if not (_constant(rotations[:, node], 1.0) and _constant(translations[:, node], scale)):
            return node

        node = int(kids[0])
        if node >= n - 1:
            return node


# cgspeed's CMU conversions: names no other rig uses together.
_CGSPEED = frozenset({"Hips", "LHipJoint", "RHipJoint", "LowerBack", "Spine1", "Neck1"})
_BANDAI = frozenset({"joint_Root", "Hips", "UpperLeg_L", "UpperLeg_R", "Shoulder_L"})


def known_unit_mm(names: Sequence[str]) -> float | None:
    """Millimetres per length unit for rigs whose convention is known, else ``None``.

    BVH files carry no unit. Two conventions are recognised by their joint
    names: Bruce Hahne's cgspeed conversions of the CMU database (``LHipJoint``,
    ``LowerBack``, ``Spine1``, ``Neck1``, ...: the ASF numbers, one unit =
    1/0.45 inch = 56.44 mm) and Bandai-Namco's research datasets
    (``joint_Root``, ``UpperLeg_L``, ...: centimetres, 10 mm).

    Examples
    --------
    >>> round(known_unit_mm(["Hips", "LHipJoint", "RHipJoint", "LowerBack", "Spine1", "Neck1"]), 2)
    56.44
    >>> known_unit_mm(["joint_Root", "Hips", "UpperLeg_L", "UpperLeg_R", "Shoulder_L"])
    10.0
    >>> known_unit_mm(["pelvis", "thigh"]) is None
    True
    """
    have = set(names)
    if _CGSPEED <= have:
        return CMU_UNIT_MM
    if _BANDAI <= have:
        return 10.0
    return None


def asf_unit_mm(length: float) -> float | None:
    """Millimetres per unit of an ASF file with ``:units length <length>``.

    The Acclaim ``length`` is a scale: file values are ``length`` times the
    base unit, which is the inch in the CMU database (the only public ASF
    source; ``length 0.45`` gives 56.44 mm). ``None`` for a non-positive value.

    Examples
    --------
    >>> round(asf_unit_mm(0.45), 3)
    56.444
    >>> asf_unit_mm(1.0)
    25.4
    """
    if not (np.isfinite(length) and length > 0):
        return None
    return 25.4 / float(length)


def is_reference_frame(
    rotation_values: NDArray[np.float64],
    root_positions: NDArray[np.float64],
    root_rotation_values: NDArray[np.float64],
    scale: float,
) -> bool:
    """Whether frame 0 is a synthetic reference pose (cgspeed style), by what it is.

    A made-up frame has every rotation channel a whole number of degrees while
    the next frame (captured) does not, it is the rest pose (the root's
    rotation channels all 0 and at least half of all rotation channels 0), and
    it sits at the next frame's root position. A captured first frame, even a
    glitched one, has fractional angles; a file written with whole-degree
    angles everywhere is not flagged (its next frame is whole too).

    Parameters
    ----------
    rotation_values : ndarray, shape (n_frames, n_rotation_channels)
        All rotation channels, degrees, at least the first two frames.
    root_positions : ndarray, shape (n_frames, k)
        The position channels of the body's root (and of static nodes above it).
    root_rotation_values : ndarray, shape (n_frames, m)
        The rotation channels of the body's root (and of static nodes above it).
    scale : float
        The skeleton's size (tolerance for the root position).

    Returns
    -------
    bool

    Examples
    --------
    >>> import numpy as np
    >>> rot = np.array([[0.0, 0, -21, 0], [1.5, -2.25, -20.1, 3.7], [1.6, -2.2, -20.0, 3.9]])
    >>> pos = np.array([[4.4, 17.9, -21.1], [4.4, 17.9, -21.1], [4.41, 17.88, -20.9]])
    >>> is_reference_frame(rot, pos, rot[:, :2], 10.0)
    True
    >>> is_reference_frame(rot[1:], pos[1:], rot[1:, :2], 10.0)
    False
    """
    if len(rotation_values) < 2 or rotation_values.shape[1] == 0:
        return False
    first, second = rotation_values[0], rotation_values[1]

    def whole(v: NDArray[np.float64]) -> bool:
        return bool(np.all(np.abs(v - np.round(v)) < 1e-6))

    if not whole(first) or whole(second):
        return False
    if not np.all(np.abs(root_rotation_values[0]) < 1e-6):
        return False
    if np.count_nonzero(np.abs(first) < 1e-6) < 0.5 * first.size:
        return False
    if root_positions.shape[1]:
        tol = 1e-6 * max(scale, 1.0)
        if not np.all(np.abs(root_positions[0] - root_positions[1]) <= tol):
            return False
    return True
