"""A virtual X display (Xvfb) for running the viewer without a screen: a test helper, also imported by the
viewer benchmark (tools/bench/view.py imports it through bench.characters.test_helper)."""

from __future__ import annotations

import os
import subprocess


def start_xvfb(size: str = "1280x900x24") -> tuple[subprocess.Popen[bytes], str]:
    """(server, display name such as ':3'): Xvfb on a free display number, with GLX for MuJoCo's viewer.

    ``-displayfd`` has Xvfb choose the number and write it to a pipe once it is ready for clients.
    Raises RuntimeError if it exits without naming a display.
    """
    read, write = os.pipe()
    server = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", size, "+extension", "GLX", "-nolisten", "tcp"],
        pass_fds=(write,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    with os.fdopen(read) as pipe:
        number = pipe.readline().strip()
    if not number:
        server.kill()
        server.wait()
        raise RuntimeError("Xvfb did not start")
    return server, f":{number}"
