"""kinrig: character kinematics on MuJoCo, from CS520 rig bundles to a Dynamixel servo puppet."""

from kinrig.bundle import load_bundle, write_bundle
from kinrig.errors import BundleError, BundleWarning, InputError, KinrigError
from kinrig.mjcf import build_model, build_spec, mjcf_xml, write_model
from kinrig.naming import RigIndex
from kinrig.rig import JointLimit, Rig, SkinWeights

__all__ = [
    "BundleError",
    "BundleWarning",
    "InputError",
    "JointLimit",
    "KinrigError",
    "Rig",
    "RigIndex",
    "SkinWeights",
    "build_model",
    "build_spec",
    "load_bundle",
    "mjcf_xml",
    "write_bundle",
    "write_model",
]
__version__ = "0.1.0"
