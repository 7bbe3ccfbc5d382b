"""Where kinrig's own files are: the bundled character, its MJCF, the puppet configs; and the course's bundles.

kinrig's data travels inside the package as ``kinrig/_data/{data,models,hardware}``. In a checkout those three
are symlinks to the repository's top-level ``data/``, ``models/`` and ``hardware/`` (the design: the character
and the puppet configs sit at the top, where a user finds them); in a wheel or sdist they are copies, listed as
package data in ``pyproject.toml``. Either way the layout inside ``_data`` mirrors the repository, so relative
paths inside the files (``character = "../data/critter/skin.config"`` in ``hardware/critter.toml``) hold in both.
The files are found with :mod:`importlib.resources`, never by walking up from the package folder.

The course's CS520 bundles are not kinrig's: they are read in place, from ``$KINRIG_COURSE_DATA`` (the folder
holding ``armadillo/``, ``hand/``, ``dragon/``) or, in a source checkout only, from ``../shared/data/cs520``
beside it. With neither, :func:`course_data` raises a one-line error saying so.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

from kinrig.core.errors import InputError, KinrigError

DEFAULT_CHARACTER = "critter"
#: The environment variable naming the course's bundle folder (``…/data/cs520``).
COURSE_DATA_VARIABLE = "KINRIG_COURSE_DATA"


def data_root() -> Path:
    """The folder holding kinrig's own ``data/``, ``models/`` and ``hardware/`` (as installed)."""
    root = files("kinrig") / "_data"
    if not isinstance(root, Path):  # a zip import: the bundles are read by path, so they must be files
        raise KinrigError(f"kinrig's data ({root}) is not on the file system; install kinrig unzipped")
    return root


def default_bundle() -> Path:
    """``skin.config`` of the bundled character (``data/critter``), the default of every command."""
    return data_root() / "data" / DEFAULT_CHARACTER / "skin.config"


def character_name(path: str | Path) -> str:
    """What a clip's ``# character:`` line says for the bundle at ``path`` (its skin.config or folder).

    The bundled character, by whatever path it is reached, is ``critter`` (so is the name itself): a clip moved to
    another machine or venv still finds it. Any other bundle is ``path`` as given, not resolved (a relative path
    stays relative to the folder the command ran in), with a ``./`` before a relative path that reads ``critter``.
    :func:`named_character` reads it back.
    """
    text = str(path)
    given = Path(path)
    config = given / "skin.config" if given.is_dir() else given
    if not given.exists():
        return text
    try:
        if config.samefile(default_bundle()):
            return DEFAULT_CHARACTER
    except OSError:  # no such skin.config, or no bundled one: not the bundled character
        pass
    return f".{os.sep}{text}" if text == DEFAULT_CHARACTER else text


def named_character(name: str) -> Path:
    """The bundle a clip's ``# character:`` line names (:func:`character_name`): ``critter`` is the bundled
    character, anything else a path (a relative one from the current folder)."""
    return default_bundle() if name == DEFAULT_CHARACTER else Path(name)


def default_model() -> Path:
    """The bundled character's MJCF (``models/critter.xml``, what ``kinrig convert`` writes for it)."""
    return data_root() / "models" / f"{DEFAULT_CHARACTER}.xml"


def bundled_puppets() -> list[str]:
    """Names of the puppet configs kinrig ships (``hardware/NAME.toml``)."""
    return sorted(path.stem for path in (data_root() / "hardware").glob("*.toml"))


def puppet_config(value: str | Path) -> Path:
    """A puppet config given by path, or by the name of a bundled one (``critter`` → ``hardware/critter.toml``).

    A path that exists wins; a bare name (no folder, optional ``.toml``) is looked up among the bundled configs.
    Anything else is an :class:`InputError` naming what was asked for and the bundled names.
    """
    path = Path(value)
    if path.exists():
        return path
    if path.parent == Path(".") and path.suffix in ("", ".toml"):
        bundled = data_root() / "hardware" / f"{path.stem}.toml"
        if bundled.is_file():
            return bundled
    names = ", ".join(bundled_puppets())
    raise InputError(path, f"puppet config not found (give a path, or a bundled name: {names})")


def _checkout_course_data() -> Path | None:
    """``../shared/data/cs520`` beside a source checkout that kinrig is imported from, if both exist."""
    package = Path(__file__).resolve().parent.parent  # kinrig/ (this module is kinrig/io/paths.py)
    checkout = package.parent
    if not (checkout / "pyproject.toml").is_file():  # an installed kinrig: no checkout, no fallback
        return None
    candidate = checkout.parent / "shared" / "data" / "cs520"
    return candidate if candidate.is_dir() else None


def find_course_data() -> Path | None:
    """The course's bundle folder: ``$KINRIG_COURSE_DATA``, else a checkout's ``../shared/data/cs520``, else None."""
    configured = os.environ.get(COURSE_DATA_VARIABLE)
    if configured:
        return Path(configured)
    return _checkout_course_data()


def course_data() -> Path:
    """:func:`find_course_data`, or a one-line :class:`KinrigError` saying how to point kinrig at the bundles."""
    found = find_course_data()
    if found is None:
        raise KinrigError(
            f"the course's bundles are not here: set {COURSE_DATA_VARIABLE} to the folder holding "
            "armadillo/, hand/ and dragon/ (CS520's data/cs520)"
        )
    return found


def character_bundle(name: str) -> Path:
    """``skin.config`` of a character by name: the bundled ``critter``, or a course bundle (``armadillo`` …)."""
    return default_bundle() if name == DEFAULT_CHARACTER else course_bundle(name)


def course_bundle(name: str) -> Path:
    """``skin.config`` of the course bundle ``name`` (``armadillo``, ``hand``, ``dragon``)."""
    return course_data() / name / "skin.config"
