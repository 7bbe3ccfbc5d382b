"""kinrig: character kinematics on MuJoCo, from CS520 rig bundles to a Dynamixel servo puppet.

The packages are the architecture; each imports only from the layers below it (``tests/test_layers.py``)::

    commands                          the ``kinrig`` command line
    viewer | render | retarget | servo | scene
                                      interactive viewer, offscreen frames, BVH onto a rig, Dynamixel puppet,
                                      what is shown (character, stage, per-frame session, scripts, playback)
    ik | skinning                     inverse kinematics on MuJoCo Jacobians; LBS/DQS and automatic weights
    io                                files: bundles, OBJ, clips, BVH, glTF, atomic writes, bundled data
    core                              the rig, rotations, poses, the rig → MJCF converter, names in the model
"""

from kinrig import _moved
from kinrig._version import __version__
from kinrig.core.errors import BundleError, BundleWarning, InputError, KinrigError
from kinrig.core.mjcf import build_model, build_spec, mjcf_xml
from kinrig.core.naming import RigIndex
from kinrig.core.rig import JointLimit, Rig, SkinWeights
from kinrig.io.bundle import load_bundle, write_bundle
from kinrig.io.model import write_model

_moved.install()

__all__ = [
    "BundleError",
    "BundleWarning",
    "InputError",
    "JointLimit",
    "KinrigError",
    "Rig",
    "RigIndex",
    "SkinWeights",
    "__version__",
    "build_model",
    "build_spec",
    "load_bundle",
    "mjcf_xml",
    "write_bundle",
    "write_model",
]
