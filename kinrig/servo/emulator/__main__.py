"""``python -m kinrig.servo.emulator SPEC``: see :mod:`kinrig.servo.emulator.process`."""

import sys

from kinrig.servo.emulator.process import main

sys.exit(main(sys.argv[1:]))
