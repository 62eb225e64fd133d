"""Motion-capture files, skeletons and forward kinematics (pure Python/NumPy/SciPy; no JAX import).

Readers return one :class:`Motion` value; :func:`read_motion` picks the reader by file type.

>>> from posehmm.data import read_motion                         # doctest: +SKIP
>>> m = read_motion("35_01.amc", asf="35.asf")                    # doctest: +SKIP
>>> m.num_frames, m.num_channels, m.frame_rate                    # doctest: +SKIP
(358, 62, 120.0)
>>> positions = m.skeleton.forward_kinematics(m)  # (T, J, 3)     # doctest: +SKIP
"""

from .asf_amc import parse_amc, parse_asf, read_amc, read_asf
from .body_parts import BODY_PARTS, body_part_channels
from .bvh import parse_bvh, read_bvh
from .expmap import parse_expmap, read_expmap
from .io import detect_format, read_motion
from .mhad import parse_mhad_markers, read_mhad_markers, read_mhad_skeleton
from .motion import Motion
from .kinematics import Skeleton
from .rotations import matrices_to_euler, rotation_matrices
from .skeleton import AsfBone, AsfSkeleton, BvhJoint, BvhSkeleton, make_asf_skeleton
from .writers import asf_to_bvh, write_amc, write_asf, write_bvh

__all__ = [
    "Motion",
    "read_motion",
    "detect_format",
    "read_asf",
    "parse_asf",
    "read_amc",
    "parse_amc",
    "read_bvh",
    "parse_bvh",
    "read_expmap",
    "parse_expmap",
    "read_mhad_markers",
    "parse_mhad_markers",
    "read_mhad_skeleton",
    "Skeleton",
    "AsfBone",
    "AsfSkeleton",
    "BvhJoint",
    "BvhSkeleton",
    "make_asf_skeleton",
    "body_part_channels",
    "BODY_PARTS",
    "rotation_matrices",
    "matrices_to_euler",
    "write_asf",
    "write_amc",
    "write_bvh",
    "asf_to_bvh",
]
