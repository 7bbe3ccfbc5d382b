"""The interactive viewer (``kinrig view``): MuJoCo's passive viewer with draggable targets.

:mod:`~kinrig.viewer.app` (the display loop and its wiring), :mod:`~kinrig.viewer.editing` (picks, vertex
handles, orientation targets, pins), :mod:`~kinrig.viewer.recording` (screenshots, recordings, ``--clip``
playback), :mod:`~kinrig.viewer.hud` (banner and overlay), :mod:`~kinrig.viewer.state` (the state file),
:mod:`~kinrig.viewer.passive` (the viewer handle, typed), :mod:`~kinrig.viewer.threads` (pose worker, overlay
writer), :mod:`~kinrig.viewer.picking`, :mod:`~kinrig.viewer.keys`, :mod:`~kinrig.viewer.rates`. What it shows
comes from :mod:`kinrig.scene`.
"""
