"""The interactive viewer (``kinrig view``): MuJoCo's passive viewer with draggable targets.

:mod:`~kinrig.viewer.app` (the display loop), :mod:`~kinrig.viewer.threads` (pose worker, overlay writer),
:mod:`~kinrig.viewer.picking`, :mod:`~kinrig.viewer.keys`, :mod:`~kinrig.viewer.rates`. What it shows comes from
:mod:`kinrig.scene`.
"""
