"""kinrig.viewer.passive.PassiveViewer names members that MuJoCo's viewer handle has, called as kinrig calls them:
mypy checks the viewer's calls against the Protocol, this test checks the Protocol against the installed MuJoCo."""

from __future__ import annotations

import inspect

import mujoco.viewer

from kinrig.viewer.passive import PassiveViewer


def test_every_member_of_the_protocol_is_a_member_of_mujocos_handle() -> None:
    members = [name for name in vars(PassiveViewer) if not name.startswith("_")]
    assert {"lock", "sync", "cam", "perturb", "set_texts"} <= set(members)
    for name in members:
        ours, theirs = getattr(PassiveViewer, name), getattr(mujoco.viewer.Handle, name, None)
        assert theirs is not None, f"mujoco.viewer.Handle has no {name}"
        assert isinstance(theirs, property) == isinstance(ours, property), name
        if not isinstance(ours, property):
            arguments = [object()] * (len(inspect.signature(ours).parameters) - 1)
            inspect.signature(theirs).bind(object(), *arguments)  # raises TypeError if it takes other arguments
