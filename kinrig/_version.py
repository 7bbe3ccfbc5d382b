"""kinrig's version, in one place (the package metadata and the glTF ``generator`` read it)."""

__version__ = "0.1.0"
